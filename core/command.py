"""What every weldseam entry point shares: usage errors and exceptions -> one line and an exit status.

``weldseam`` (:mod:`weldseam.cli`), ``python -m weldseam.graph`` and the benchmarks'
own parsers use these, so a bad argument or a bad file reads the same whichever
door it came through (CONTRACTS.md: one ``error:`` line, exit 2; no traceback).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

from weldseam.errors import InputError, WeldseamError


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a usage error is one ``error:`` line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"error: {self.prog}: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def one_line(exc: BaseException) -> str:
    """The message on one line, whatever a library put in it (the contract is one error line)."""
    return "; ".join(part.strip() for part in str(exc).splitlines() if part.strip())


def run_command(handler: Callable[[], int | None]) -> int:
    """Run a command's handler; its exceptions become one ``error:`` line and an exit status:
    2 bad input, 1 a failure the user can act on, 130 Ctrl-C, 1 a bug (traceback only with
    ``WELDSEAM_DEBUG=1``); a closed pipe (``| head``) is a normal end."""
    try:
        return int(handler() or 0)
    except InputError as exc:
        sys.stderr.write(f"error: {one_line(exc)}\n")
        return 2
    except WeldseamError as exc:
        sys.stderr.write(f"error: {one_line(exc)}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug, not the user's fault; still no traceback
        if os.environ.get("WELDSEAM_DEBUG"):
            raise
        sys.stderr.write(
            f"error: internal error: {type(exc).__name__}: {exc} "
            "(set WELDSEAM_DEBUG=1 for a traceback and please report it)\n"
        )
        return 1
