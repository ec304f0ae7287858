"""Atomic file output: a reader never sees a half-written result.

Outputs are checked before any work (:func:`check_output_path`: the folder exists,
the path is not a folder, a device or a pipe), and the atomic rename never goes over
anything but a regular file, so ``--out /dev/full`` fails cleanly instead of
replacing the device node.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator


def read_bytes(path: str | os.PathLike) -> bytes:
    """The whole file; one that cannot be read is an InputError naming it with the system's reason
    (the one home of what every reader of PCD, PLY and calibration files did on its own)."""
    from weldseam.errors import InputError

    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), os.fspath(path)) from None


def check_output_path(path: str | os.PathLike) -> Path:
    """Raise InputError unless ``path`` can take an output file (call before doing the work).

    Its folder must exist and be writable; ``path`` itself must not exist or be a
    regular file (a symlink to one is fine: the link is replaced, as with any editor).
    """
    import stat

    from weldseam.errors import InputError

    path = Path(path)
    if not str(path) or str(path).endswith(os.sep):
        raise InputError("output path names a folder, not a file", path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError("output folder does not exist", parent)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError("output folder is not writable", parent)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise InputError(f"cannot use as an output: {exc.strerror}", path) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError("output path is a folder", path)
    if not stat.S_ISREG(st.st_mode):
        raise InputError("output path exists and is not a regular file (a device, pipe or socket): "
                         "refusing to replace it", path)
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched.
    Refuses (InputError) when ``path`` is anything but a regular file or absent.
    """
    path = check_output_path(path)
    parent = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes 0600 files; an output gets the permissions any new file would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        check_output_path(path)          # again: something may have appeared there meanwhile
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def write_json_atomic(path: str | os.PathLike, obj: Any, *, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON; NaN and infinity become ``null`` (strict JSON)."""
    text = json.dumps(_finite(obj), indent=indent, allow_nan=False)
    write_bytes_atomic(path, (text + "\n").encode())


def write_with(path: str | os.PathLike, writer: Callable[[Path], None]) -> None:
    """Call ``writer(tmp_path)`` and move the result to ``path`` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)


def _finite(obj: Any) -> Any:
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        return obj
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, np.generic):
        return _finite(obj.item())
    return obj
