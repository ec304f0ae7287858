"""``python -m weldseam.graph run|router ...``: the graph commands alone (same handlers as ``weldseam``).

Starts without importing the other subsystems' command modules, which makes it the
lightest way to run a cell on a robot-side host. An application entry point (the
top layer of docs/architecture.md) that keeps this address; the commands live in
:mod:`weldseam.apps.run`.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from weldseam.apps import run
    from weldseam.command import ArgumentParser, run_command

    parser = ArgumentParser(prog="weldseam")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    run.register(sub)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return run_command(lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
