"""NumPy ``.npz`` clouds, the simplest way to hand arrays to weldseam.

Keys: ``points`` (``H x W x 3`` or ``N x 3``) or ``depth`` (``H x W``, metres)
with ``intrinsics`` (``[fx, fy, cx, cy]``); optional ``colors``, ``stamp``,
``seq``, ``frame_id``.
"""

from __future__ import annotations

import os
import zipfile
import zlib

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.errors import InputError
from weldseam.fileio import write_with


def read_npz(path: str | os.PathLike) -> Frame:
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError("No such file or directory", path) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, NotImplementedError, RuntimeError, KeyError,
            zlib.error) as exc:
        # damaged zip members: unknown compression flags, encryption, bad deflate streams
        raise InputError(f"not a readable .npz file ({type(exc).__name__}: {exc})", path) from None
    intr = None
    if "intrinsics" in arrays:
        k = arrays["intrinsics"]
        if k.dtype.kind not in "iuf" or k.size != 4:
            raise InputError("'intrinsics' must hold four numbers [fx, fy, cx, cy]", path)
        k = k.astype(np.float64).ravel()
        if not np.all(np.isfinite(k)) or k[0] <= 0 or k[1] <= 0:
            raise InputError("'intrinsics' must be finite with fx, fy > 0", path)
    if "points" in arrays:
        pts = arrays["points"]
        if pts.dtype.kind != "f":
            raise InputError(f"'points' must be floating point, got {pts.dtype}", path)
        if pts.ndim not in (2, 3) or pts.shape[-1] != 3:
            raise InputError(f"'points' must be N x 3 or H x W x 3, got shape {pts.shape}", path)
        if "intrinsics" in arrays and pts.ndim == 3:
            intr = CameraIntrinsics(pts.shape[1], pts.shape[0], *map(float, k))
    elif "depth" in arrays:
        depth = arrays["depth"]
        if depth.dtype.kind not in "iuf":
            raise InputError(f"'depth' must be numeric, got {depth.dtype}", path)
        if depth.ndim != 2 or "intrinsics" not in arrays:
            raise InputError("'depth' must be H x W and come with 'intrinsics'", path)
        intr = CameraIntrinsics(depth.shape[1], depth.shape[0], *map(float, k))
        from weldseam.cloud.frame import depth_to_points

        pts = depth_to_points(depth, intr)
    else:
        raise InputError("npz holds neither 'points' nor 'depth'", path)
    if pts.size == 0:
        raise InputError("cloud has no points", path)
    colors = arrays.get("colors")
    if colors is not None and (colors.dtype.kind not in "iuf" or colors.shape[:-1] != pts.shape[:-1]
                               or colors.shape[-1] not in (3, 4)):
        raise InputError(f"'colors' must be numeric with one RGB(A) per point, got {colors.dtype} "
                         f"{colors.shape}", path)
    return Frame(points=pts.astype(np.float32), colors=colors, intrinsics=intr,
                 stamp=_scalar_int(arrays, "stamp", path), seq=_scalar_int(arrays, "seq", path),
                 frame_id=_scalar_str(arrays, "frame_id", "camera", path), meta={"format": "npz"})


def _scalar_int(arrays: dict, key: str, path: str) -> int:
    if key not in arrays:
        return 0
    v = arrays[key]
    if v.size != 1 or v.dtype.kind not in "iu":
        raise InputError(f"'{key}' must be one integer, got {v.dtype} of shape {v.shape}", path)
    return int(v.ravel()[0])


def _scalar_str(arrays: dict, key: str, default: str, path: str) -> str:
    if key not in arrays:
        return default
    v = arrays[key]
    if v.size != 1 or v.dtype.kind != "U":
        raise InputError(f"'{key}' must be one string, got {v.dtype} of shape {v.shape}", path)
    return str(v.ravel()[0])


def write_npz(path: str | os.PathLike, frame: Frame) -> None:
    arrays = {"points": frame.points, "stamp": np.int64(frame.stamp), "seq": np.int64(frame.seq),
              "frame_id": np.str_(frame.frame_id)}
    if frame.colors is not None:
        arrays["colors"] = frame.colors
    if frame.intrinsics is not None:
        k = frame.intrinsics
        arrays["intrinsics"] = np.array([k.fx, k.fy, k.cx, k.cy])

    def save(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    write_with(path, save)
