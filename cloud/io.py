"""Read any supported cloud file by its content, not its name."""

from __future__ import annotations

import os
from typing import Callable

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.errors import InputError

MCAP_MAGIC = b"\x89MCAP0\r\n"

#: kind (as :func:`sniff` names it) -> reader(path, frame, topic) -> Frame, for the kinds another
#: package reads (MCAP recordings, rosbag2 bags: weldseam.recording). A reader registers itself
#: with :func:`register_reader` or is declared in the entry-point group ``weldseam.cloud_readers``
#: (pyproject.toml) and loaded on first use, so this package never imports the one above it.
_READERS: dict[str, Callable[..., Frame]] = {}


def register_reader(kind: str, reader: Callable[..., Frame]) -> None:
    """Read files that :func:`sniff` calls ``kind`` with ``reader(path, frame, topic)``."""
    _READERS[kind] = reader


def _reader(kind: str, path: str) -> Callable[..., Frame]:
    if kind not in _READERS:
        from weldseam.plugins import entry_points

        declared = entry_points("weldseam.cloud_readers").get(kind)
        try:
            if declared is None:
                raise ImportError(kind)
            _READERS[kind] = declared.load()
        except ImportError:
            raise InputError("MCAP support is not installed", path) from None
    return _READERS[kind]


def sniff(path: str | os.PathLike) -> str:
    """Return 'pcd', 'ply', 'npz' or 'mcap' from the file's first bytes ('rosbag2' for a
    rosbag2 bag folder, one with a ``metadata.yaml``)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        if os.path.isfile(os.path.join(path, "metadata.yaml")):
            return "rosbag2"
        raise InputError("is a folder, not a cloud file (nor a rosbag2 bag: no metadata.yaml)", path)
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), path) from None
    if not head:
        raise InputError("file is empty", path)
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(b"ply"):
        return "ply"
    if head.startswith(b"PK\x03\x04"):
        return "npz"
    text = head.lstrip()
    if text.startswith((b"#", b"VERSION", b"FIELDS")):
        return "pcd"
    raise InputError("unknown format (expected PCD, PLY, NPZ or MCAP)", path)


def read_cloud(path: str | os.PathLike, frame: int = 0, *, topic: str | None = None,
               require_valid: bool = True) -> Frame:
    """Read one frame from a PCD, PLY, NPZ or MCAP file, or a rosbag2 bag folder.

    ``frame`` picks the Nth depth frame of a recording or bag, ``topic`` its topic.
    Organized clouds without stored intrinsics get intrinsics estimated from their
    pixel grid. With ``require_valid`` a cloud without a single finite point is an error.
    """
    path = os.fspath(path)
    kind = sniff(path)
    if kind == "pcd":
        from weldseam.cloud.pcd import read_pcd

        out = read_pcd(path)
    elif kind == "ply":
        from weldseam.cloud.ply import read_ply

        out = read_ply(path)
    elif kind == "npz":
        from weldseam.cloud.npz import read_npz

        out = read_npz(path)
    else:
        out = _reader(kind, path)(path, frame, topic)
    if out.n_points == 0:
        raise InputError("cloud has no points", path)
    if require_valid:
        n_valid = out.n_valid
        if n_valid == 0:
            raise InputError("cloud has no valid points (all NaN or infinite)", path)
        far = np.abs(out.valid_points()).max()
        if far > 1e6:
            raise InputError(f"cloud has absurd coordinates (|{far:.3g}| m)", path)
    if out.organized and out.intrinsics is None:
        out.intrinsics = CameraIntrinsics.estimate(out.points)
    out.meta.setdefault("path", path)
    return out


def write_cloud(path: str | os.PathLike, frame: Frame) -> None:
    """Write by extension: .pcd (binary_compressed), .ply or .npz."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".pcd":
        from weldseam.cloud.pcd import write_pcd

        write_pcd(path, frame)
    elif ext == ".ply":
        from weldseam.cloud.ply import write_ply

        write_ply(path, frame)
    elif ext == ".npz":
        from weldseam.cloud.npz import write_npz

        write_npz(path, frame)
    else:
        raise InputError(f"cannot write {ext or 'files without extension'} (use .pcd, .ply or .npz)", path)
