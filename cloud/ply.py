"""PLY point clouds: the ``vertex`` element's x, y, z (and red, green, blue).

Reads ascii, binary_little_endian and binary_big_endian; writes binary. Faces
and other elements are skipped, so meshes read as their vertices.
"""

from __future__ import annotations

import os

import numpy as np

from weldseam.cloud.frame import Frame
from weldseam.errors import InputError
from weldseam.fileio import read_bytes, write_bytes_atomic

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
MAX_ELEMENTS = 200_000_000


def read_ply(path: str | os.PathLike) -> Frame:
    path = os.fspath(path)
    data = read_bytes(path)
    if not data.startswith(b"ply"):
        raise InputError("not a PLY file (no 'ply' magic)", path)
    end = data.find(b"end_header")
    if end < 0:
        raise InputError("PLY header has no end_header", path)
    newline = data.find(b"\n", end)
    if newline < 0:
        raise InputError("PLY header: no line break after end_header", path)
    body = newline + 1
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise InputError("PLY header is not ASCII", path) from None
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str | None, str]]]] = []
    for line in lines[1:]:
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif parts[0] == "element" and len(parts) == 3:
            try:
                count = int(parts[2])
            except ValueError:
                raise InputError(f"PLY element count {parts[2]!r} is not a number", path) from None
            if not 0 <= count <= MAX_ELEMENTS:
                raise InputError(f"PLY element {parts[1]} claims {count} items", path)
            elements.append((parts[1], count, []))
        elif parts[0] == "property" and elements:
            if parts[1] == "list" and len(parts) == 5:
                if parts[2] not in _TYPES or parts[3] not in _TYPES:
                    raise InputError(f"PLY property line {line!r}: unknown list types", path)
                elements[-1][2].append((parts[4], _TYPES[parts[2]], _TYPES[parts[3]]))
            elif len(parts) == 3 and parts[1] in _TYPES:
                elements[-1][2].append((parts[2], None, _TYPES[parts[1]]))
            else:
                raise InputError(f"PLY property line {line!r} not understood", path)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"PLY format {fmt!r} not supported", path)
    for name, _, props in elements:
        seen = [p[0] for p in props]
        twice = sorted({p for p in seen if seen.count(p) > 1})
        if twice:
            raise InputError(f"PLY element {name} declares property {twice[0]!r} more than once", path)
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise InputError("PLY has no vertex element", path)
    names = [p[0] for p in vertex[2]]
    for axis in "xyz":
        if axis not in names:
            raise InputError(f"PLY vertex has no {axis!r} property", path)
    n = vertex[1]
    if n == 0:
        raise InputError("cloud has no points", path)
    if fmt == "ascii":
        table = _read_ascii(data[body:], elements, path)
    else:
        table = _read_binary(data[body:], elements, "<" if fmt.endswith("little_endian") else ">", path)
    xyz = np.stack([table[a].astype(np.float32) for a in "xyz"], axis=-1)
    colors = None
    if all(c in names for c in ("red", "green", "blue")):
        colors = np.stack([table[c] for c in ("red", "green", "blue")], axis=-1).astype(np.uint8)
    return Frame(points=xyz, colors=colors, meta={"format": "ply", "encoding": fmt})


def _read_binary(body: bytes, elements, order: str, path: str) -> np.ndarray:
    offset = 0
    for name, count, props in elements:
        if any(p[1] is not None for p in props):
            if name == "vertex":
                raise InputError("PLY vertex with list properties is not supported", path)
            break  # a list element (faces) after the vertices: stop reading
        dtype = np.dtype([(p[0], order + p[2]) for p in props])
        need = dtype.itemsize * count
        if len(body) - offset < need:
            raise InputError(f"truncated: element {name} needs {need} bytes, {len(body) - offset} present", path)
        if name == "vertex":
            return np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        offset += need
    raise InputError("PLY vertex element could not be located", path)


def _read_ascii(body: bytes, elements, path: str) -> np.ndarray:
    lines = body.decode("ascii", errors="replace").splitlines()
    line_no = 0
    for name, count, props in elements:
        if name == "vertex":
            rows = lines[line_no:line_no + count]
            if len(rows) < count:
                raise InputError(f"truncated: {len(rows)} of {count} vertices present", path)
            try:
                values = np.array([r.split()[:len(props)] for r in rows], dtype=np.float64)
            except ValueError:
                raise InputError("PLY vertex rows are not numbers", path) from None
            if values.shape != (count, len(props)):
                raise InputError("PLY vertex rows have too few values", path)
            dtype = np.dtype([(p[0], p[2]) for p in props])
            table = np.empty(count, dtype=dtype)
            for i, p in enumerate(props):
                table[p[0]] = values[:, i]
            return table
        line_no += count
    raise InputError("PLY vertex element could not be located", path)


def write_ply(path: str | os.PathLike, frame: Frame) -> None:
    pts = frame.flat_points()
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if frame.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    table = np.empty(len(pts), dtype=np.dtype(fields))
    for i, a in enumerate("xyz"):
        table[a] = pts[:, i]
    if frame.colors is not None:
        c = frame.colors.reshape(-1, 3)
        table["red"], table["green"], table["blue"] = c[:, 0], c[:, 1], c[:, 2]
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\n{props}end_header\n"
    write_bytes_atomic(path, header.encode() + table.tobytes())
