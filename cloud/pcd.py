"""PCD v0.7 (PCL's format): read ascii, binary and binary_compressed; write any.

The header is checked here so that a damaged file gets a precise message; the
payload is decoded by pypcd4.
"""

from __future__ import annotations

import io
import os
import struct
from typing import Any

import numpy as np

from weldseam.cloud.frame import Frame
from weldseam.errors import InputError
from weldseam.fileio import read_bytes, write_with

MAX_POINTS = 200_000_000  # beyond any depth camera; a header asking more is damaged
_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_NUMPY = {("F", 4): np.float32, ("F", 8): np.float64, ("U", 1): np.uint8, ("U", 2): np.uint16,
          ("U", 4): np.uint32, ("U", 8): np.uint64, ("I", 1): np.int8, ("I", 2): np.int16,
          ("I", 4): np.int32, ("I", 8): np.int64}


def parse_header(data: bytes, path: str) -> tuple[dict[str, Any], int]:
    """Parse the text header; return it and the byte offset of the payload."""
    header: dict[str, Any] = {}
    offset = 0
    for _ in range(64):
        end = data.find(b"\n", offset)
        if end < 0:
            raise InputError("not a PCD file (no DATA line in the header)", path)
        try:
            line = data[offset:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise InputError("not a PCD file (binary bytes in the header)", path) from None
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise InputError(f"not a PCD file (unknown header line {line[:40]!r})", path)
        header[key] = value.split()
        if key == "DATA":
            break
    else:
        raise InputError("not a PCD file (header too long)", path)
    return _check_header(header, path), offset


def _ints(header: dict[str, Any], key: str, path: str) -> list[int]:
    try:
        return [int(v) for v in header[key]]
    except (KeyError, ValueError):
        raise InputError(f"PCD header has a missing or bad {key} line", path) from None


def _check_header(h: dict[str, Any], path: str) -> dict[str, Any]:
    if "FIELDS" not in h or "DATA" not in h:
        raise InputError("PCD header lacks FIELDS or DATA", path)
    fields = h["FIELDS"]
    n = len(fields)
    size = _ints(h, "SIZE", path)
    types = [t.upper() for t in h.get("TYPE", [])]
    count = _ints(h, "COUNT", path) if "COUNT" in h else [1] * n
    if not (len(size) == len(types) == len(count) == n):
        raise InputError("PCD header: FIELDS, SIZE, TYPE and COUNT have different lengths", path)
    for f, t, s in zip(fields, types, size):
        if (t, s) not in _NUMPY:
            raise InputError(f"PCD field {f!r} has unsupported type {t}{s}", path)
    for axis in "xyz":
        if axis not in fields:
            raise InputError(f"PCD has no {axis!r} field (fields: {' '.join(fields)})", path)
        i = fields.index(axis)
        if types[i] != "F" or count[i] != 1:
            raise InputError(f"PCD field {axis!r} must be a float (TYPE F, COUNT 1), got {types[i]}{size[i]} x{count[i]}", path)
    width = _ints(h, "WIDTH", path)[0]
    height = _ints(h, "HEIGHT", path)[0] if "HEIGHT" in h else 1
    points = _ints(h, "POINTS", path)[0] if "POINTS" in h else width * height
    if width < 0 or height < 0 or points < 0:
        raise InputError("PCD header has a negative size", path)
    if points != width * height:
        raise InputError(f"PCD header: POINTS {points} != WIDTH {width} x HEIGHT {height}", path)
    if points > MAX_POINTS:
        raise InputError(f"PCD header claims {points} points, more than any depth camera gives", path)
    data = h["DATA"][0].lower()
    if data not in ("ascii", "binary", "binary_compressed"):
        raise InputError(f"PCD DATA {data!r} is not ascii, binary or binary_compressed", path)
    return {"fields": fields, "size": size, "type": types, "count": count, "width": width,
            "height": height, "points": points, "data": data, "viewpoint": h.get("VIEWPOINT")}


def read_pcd(path: str | os.PathLike) -> Frame:
    path = os.fspath(path)
    data = read_bytes(path)
    h, offset = parse_header(data, path)
    n = h["points"]
    if n == 0:
        raise InputError("cloud has no points", path)
    row = sum(s * c for s, c in zip(h["size"], h["count"]))
    payload = len(data) - offset
    if h["data"] == "binary" and payload < n * row:
        raise InputError(f"truncated: {payload} payload bytes, the header needs {n * row}", path)
    if h["data"] == "binary_compressed":
        if payload < 8:
            raise InputError("truncated: no compressed block", path)
        csize, usize = struct.unpack("<II", data[offset:offset + 8])
        if usize != n * row:
            raise InputError(f"damaged: compressed block unpacks to {usize} bytes, the header needs {n * row}", path)
        if csize > payload - 8:
            raise InputError(f"truncated: compressed block of {csize} bytes, {payload - 8} present", path)
    try:
        from pypcd4 import PointCloud

        pc = PointCloud.from_fileobj(io.BytesIO(data))
        table = np.atleast_1d(pc.pc_data)        # a one-point ascii cloud comes back 0-d
    except Exception as exc:  # pypcd4 raises many kinds; all mean a damaged payload
        first = (str(exc).strip().splitlines() or [""])[0]     # pydantic errors run over many lines
        raise InputError(f"cannot decode the {h['data']} payload ({type(exc).__name__}: {first})", path) from None
    if len(table) != n:
        raise InputError(f"truncated: {len(table)} of {n} points present", path)
    xyz = np.stack([np.asarray(table[a], dtype=np.float32) for a in "xyz"], axis=-1)
    colors = None
    names = table.dtype.names or ()
    for key in ("rgb", "rgba"):
        if key in names:
            raw = np.ascontiguousarray(table[key])
            packed = raw.view(np.uint32) if raw.dtype.itemsize == 4 else raw.astype(np.uint32)
            colors = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=-1).astype(np.uint8)
            break
    if h["height"] > 1:
        xyz = xyz.reshape(h["height"], h["width"], 3)
        if colors is not None:
            colors = colors.reshape(h["height"], h["width"], 3)
    meta = {"format": "pcd", "encoding": h["data"], "fields": list(h["fields"])}
    viewpoint = _viewpoint(h.get("viewpoint"), path)
    if viewpoint is not None:
        meta["viewpoint"] = viewpoint
    return Frame(points=xyz, colors=colors, meta=meta)


IDENTITY_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def _viewpoint(values: list[str] | None, path: str) -> list[float] | None:
    """The header's ``VIEWPOINT tx ty tz qw qx qy qz`` (the sensor pose in the cloud's frame), or None."""
    if values is None:
        return None
    try:
        vp = [float(v) for v in values]
    except ValueError:
        raise InputError(f"PCD VIEWPOINT {' '.join(values)!r} is not 7 numbers", path) from None
    if len(vp) != 7 or not np.all(np.isfinite(vp)):
        raise InputError(f"PCD VIEWPOINT {' '.join(values)!r} is not 7 finite numbers", path)
    if np.linalg.norm(vp[3:]) < 1e-6:
        raise InputError("PCD VIEWPOINT has a zero rotation quaternion", path)
    return vp


def viewpoint_is_identity(viewpoint) -> bool:
    """True for a missing VIEWPOINT or PCL's default ``0 0 0 1 0 0 0`` (no sensor pose recorded)."""
    if viewpoint is None:
        return True
    vp = np.asarray(viewpoint, dtype=np.float64)
    q = vp[3:] / np.linalg.norm(vp[3:])
    return bool(np.allclose(vp[:3], 0.0, atol=1e-9) and abs(abs(q[0]) - 1.0) < 1e-9)


def write_pcd(path: str | os.PathLike, frame: Frame, encoding: str = "binary_compressed") -> None:
    """Write ``frame`` as PCD (x y z, plus packed ``rgb`` when it has colour), atomically."""
    from pypcd4 import Encoding, PointCloud

    enc = {"ascii": Encoding.ASCII, "binary": Encoding.BINARY,
           "binary_compressed": Encoding.BINARY_COMPRESSED}.get(encoding)
    if enc is None:
        raise InputError(f"PCD encoding {encoding!r} is not ascii, binary or binary_compressed")
    pts = frame.flat_points()
    cols = [pts[:, 0].copy(), pts[:, 1].copy(), pts[:, 2].copy()]
    fields: tuple[str, ...] = ("x", "y", "z")
    types: tuple[Any, ...] = (np.float32,) * 3
    if frame.colors is not None:
        c = frame.colors.reshape(-1, 3).astype(np.uint32)
        packed = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32)
        # PCL packs rgb into a float; ascii text cannot carry such bit patterns, so
        # there it is written as the unsigned integer PCL also accepts.
        ascii_text = enc == Encoding.ASCII
        cols.append(packed if ascii_text else packed.view(np.float32))
        fields += ("rgb",)
        types += (np.uint32 if ascii_text else np.float32,)
    pc = PointCloud.from_points(cols, fields, types)
    pc.metadata.width = frame.width
    pc.metadata.height = frame.height
    write_with(path, lambda tmp: pc.save(str(tmp), encoding=enc))
