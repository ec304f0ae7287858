"""The graph's wire format: a JSON header and raw little-endian array buffers.

Layout of one message::

    b"WSM1"                      4 bytes, magic and format version
    header_len                   uint32 little-endian
    header                       UTF-8 JSON object, padded with spaces to 8-byte alignment
    array buffers                each C-contiguous, little-endian, starting at a 64-byte
                                 aligned offset from the start of the message

The header holds at least ``stamp`` (capture time, ns), ``seq`` (per-publisher
counter), ``frame_id`` and ``encoding`` (what the message is, such as
``weldseam/frame``), plus ``arrays``: a list of ``{name, dtype, shape, offset}``.
Any further JSON-able keys travel as metadata. Arrays are never encoded per
element and nothing is pickled, so a message decodes in any language.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

MAGIC = b"WSM1"
ALIGN = 64
_ALLOWED_DTYPES = {"u1", "i1", "u2", "i2", "u4", "i4", "u8", "i8", "f4", "f8", "b1"}
MAX_HEADER = 1 << 20


class MessageError(ValueError):
    """A message that cannot be decoded (wrong magic, bad header, truncated buffer)."""


@dataclass
class Message:
    """One graph message. ``arrays`` keep their names, dtypes and shapes."""

    encoding: str
    stamp: int = 0
    seq: int = 0
    frame_id: str = "camera"
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())


def _pad(n: int, align: int) -> int:
    return (-n) % align


def encoded_size(msg: Message) -> int:
    """Bytes that :func:`encode` will produce (to size a shared-memory buffer)."""
    text, body, _ = _layout(msg)
    return 8 + len(text) + body


def _layout(msg: Message) -> tuple[bytes, int, list[tuple[np.ndarray, int]]]:
    specs = []
    arrays = []
    for name, a in msg.arrays.items():
        a = np.asarray(a)
        if a.dtype.byteorder == ">" or (a.dtype.byteorder == "=" and not np.little_endian):
            a = a.astype(a.dtype.newbyteorder("<"))
        code = a.dtype.str.lstrip("<>|=")
        if code not in _ALLOWED_DTYPES:
            raise MessageError(f"array {name!r}: dtype {a.dtype} cannot travel")
        arrays.append((name, np.ascontiguousarray(a)))
        specs.append({"name": name, "dtype": code, "shape": list(a.shape)})
    header = {"encoding": msg.encoding, "stamp": int(msg.stamp), "seq": int(msg.seq),
              "frame_id": msg.frame_id, **msg.meta, "arrays": specs}
    # Offsets depend on the header length, which depends on the offsets' digits:
    # reserve generously and fix up once.
    for spec in specs:
        spec["offset"] = 0
    for _ in range(3):
        text = json.dumps(header, separators=(",", ":")).encode()
        text += b" " * _pad(8 + len(text), 8)
        pos = 8 + len(text)
        placed = []
        changed = False
        for spec, (_, a) in zip(specs, arrays):
            pos += _pad(pos, ALIGN)
            if spec["offset"] != pos:
                spec["offset"] = pos
                changed = True
            placed.append((a, pos))
            pos += a.nbytes
        if not changed:
            return text, pos - 8 - len(text), placed
    raise MessageError("could not lay out the message header")  # pragma: no cover


def encode(msg: Message) -> bytes:
    """Serialise ``msg`` into one contiguous ``bytes`` object."""
    text, body, placed = _layout(msg)
    out = bytearray(8 + len(text) + body)
    encode_into(msg, out, _layout_cache=(text, body, placed))
    return bytes(out)


def encode_into(msg: Message, buf: Any, _layout_cache=None) -> int:
    """Serialise into a writable buffer (e.g. a shared-memory slice); return the size."""
    text, body, placed = _layout_cache or _layout(msg)
    total = 8 + len(text) + body
    view = memoryview(buf).cast("B")
    if len(view) < total:
        raise MessageError(f"buffer of {len(view)} bytes too small for {total}")
    view[0:4] = MAGIC
    view[4:8] = struct.pack("<I", len(text))
    view[8:8 + len(text)] = text
    for a, offset in placed:
        view[offset:offset + a.nbytes] = a.reshape(-1).view(np.uint8).data
    return total


def decode(data: Any, copy: bool = False) -> Message:
    """Parse a message from ``bytes``/``memoryview``; arrays view ``data`` unless ``copy``."""
    view = memoryview(data).cast("B") if not isinstance(data, memoryview) else data.cast("B")
    if len(view) < 8 or bytes(view[0:4]) != MAGIC:
        raise MessageError("not a weldseam message (bad magic)")
    (hlen,) = struct.unpack("<I", view[4:8])
    if hlen > MAX_HEADER or 8 + hlen > len(view):
        raise MessageError(f"header length {hlen} exceeds the message ({len(view)} bytes)")
    try:
        header = json.loads(bytes(view[8:8 + hlen]))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"header is not JSON ({exc})") from None
    if not isinstance(header, dict):
        raise MessageError("header is not a JSON object")
    try:
        specs = header.pop("arrays", [])
        encoding = str(header.pop("encoding"))
        stamp = int(header.pop("stamp"))
        seq = int(header.pop("seq"))
        frame_id = str(header.pop("frame_id"))
    except (KeyError, TypeError, ValueError) as exc:
        raise MessageError(f"header lacks a required field ({exc})") from None
    if not isinstance(specs, list) or not all(isinstance(spec, dict) for spec in specs):
        raise MessageError("header 'arrays' is not a list of array descriptions")
    arrays: dict[str, np.ndarray] = {}
    for spec in specs:
        try:
            name, code, shape, offset = spec["name"], spec["dtype"], tuple(spec["shape"]), int(spec["offset"])
        except (KeyError, TypeError, ValueError):
            raise MessageError("array description incomplete") from None
        if code not in _ALLOWED_DTYPES or any((not isinstance(s, int)) or s < 0 for s in shape):
            raise MessageError(f"array {name!r}: bad dtype or shape")
        dtype = np.dtype("<" + code if code not in ("u1", "i1", "b1") else code)
        count = math.prod(shape)
        end = offset + count * dtype.itemsize
        if offset < 8 + hlen or end > len(view):
            raise MessageError(f"array {name!r} runs past the end of the message (truncated)")
        a = np.frombuffer(view, dtype=dtype, count=count, offset=offset).reshape(shape)
        arrays[name] = a.copy() if copy else a
    return Message(encoding=encoding, stamp=stamp, seq=seq, frame_id=frame_id, arrays=arrays, meta=header)


def frame_to_message(frame, encoding: str = "weldseam/frame") -> Message:
    """A :class:`weldseam.cloud.Frame` as a message (points, optional colours, intrinsics)."""
    arrays: dict[str, np.ndarray] = {"points": frame.points}
    if frame.colors is not None:
        arrays["colors"] = frame.colors
    meta: dict[str, Any] = {}
    if frame.intrinsics is not None:
        meta["intrinsics"] = frame.intrinsics.to_dict()
    return Message(encoding=encoding, stamp=frame.stamp, seq=frame.seq, frame_id=frame.frame_id,
                   arrays=arrays, meta=meta)


def message_to_frame(msg: Message):
    from weldseam.cloud.frame import CameraIntrinsics, Frame, depth_to_points

    intr = CameraIntrinsics.from_dict(msg.meta["intrinsics"]) if "intrinsics" in msg.meta else None
    if "points" in msg.arrays:
        points = msg.arrays["points"]
    elif "depth" in msg.arrays and intr is not None:
        points = depth_to_points(msg.arrays["depth"], intr, float(msg.meta.get("depth_scale", 1.0)))
    else:
        raise MessageError("frame message has neither points nor depth with intrinsics")
    return Frame(points=np.array(points, dtype=np.float32), colors=msg.arrays.get("colors"), intrinsics=intr,
                 stamp=msg.stamp, seq=msg.seq, frame_id=msg.frame_id)


def as_meta(d: Mapping[str, Any]) -> dict[str, Any]:
    """JSON-safe copy of ``d`` for a message header."""
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


# -- loaned messages: laid out once, filled in place, sent without an encode copy ---------

_LOAN_SLACK = 512  # header bytes reserved beyond the first layout (stamp/seq digits, meta changes)


class _Loan:
    """The bytearray behind a loaned message and where its header and arrays sit."""

    def __init__(self, buf: bytearray, header_room: int, specs: list[dict], views: dict[str, np.ndarray]):
        self.buf = buf
        self.header_room = header_room
        self.specs = specs
        self.views = views


def loan_message(encoding: str, arrays: Mapping[str, tuple[Any, tuple[int, ...]]], *, frame_id: str = "camera",
                 meta: Mapping[str, Any] | None = None) -> Message:
    """A message whose arrays are writable views into its final wire buffer.

    ``arrays`` maps name -> (dtype, shape). Fill the arrays in place (``np.copyto``,
    ``out=``), set ``stamp``/``meta``, then send: the buffer goes out as it is, with
    no encode copy. The same message may be refilled and sent again once ``send``
    returned (every transport copies it out). Replacing an array object, adding
    one, or growing the header past the reserved room falls back to a normal encode.
    """
    specs = []
    for name, (dtype, shape) in arrays.items():
        dt = np.dtype(dtype).newbyteorder("<") if np.dtype(dtype).itemsize > 1 else np.dtype(dtype)
        code = dt.str.lstrip("<>|=")
        if code not in _ALLOWED_DTYPES:
            raise MessageError(f"array {name!r}: dtype {dt} cannot travel")
        specs.append({"name": name, "dtype": code, "shape": [int(s) for s in shape], "offset": 0, "_dt": dt})
    probe = {"encoding": encoding, "stamp": 2**63 - 1, "seq": 2**63 - 1, "frame_id": frame_id, **dict(meta or {}),
             "arrays": [{k: v for k, v in s.items() if k != "_dt"} | {"offset": 2**40} for s in specs]}
    room = len(json.dumps(probe, separators=(",", ":")).encode()) + _LOAN_SLACK
    room += _pad(8 + room, 8)
    pos = 8 + room
    for s in specs:
        pos += _pad(pos, ALIGN)
        s["offset"] = pos
        pos += int(np.prod(s["shape"], dtype=np.int64)) * s["_dt"].itemsize
    buf = bytearray(pos)
    views = {}
    for s in specs:
        count = int(np.prod(s["shape"], dtype=np.int64))
        views[s["name"]] = np.frombuffer(buf, dtype=s.pop("_dt"), count=count, offset=s["offset"]).reshape(s["shape"])
    msg = Message(encoding=encoding, frame_id=frame_id, arrays=dict(views), meta=dict(meta or {}))
    msg._loan = _Loan(buf, room, specs, views)  # type: ignore[attr-defined]
    return msg


def loaned_bytes(msg: Message) -> bytearray | None:
    """Write ``msg``'s header into its loaned buffer and return the buffer (None: encode instead)."""
    loan = getattr(msg, "_loan", None)
    if loan is None or msg.arrays.keys() != loan.views.keys() or \
            any(msg.arrays[k] is not v for k, v in loan.views.items()):
        return None
    header = {"encoding": msg.encoding, "stamp": int(msg.stamp), "seq": int(msg.seq), "frame_id": msg.frame_id,
              **msg.meta, "arrays": loan.specs}
    text = json.dumps(header, separators=(",", ":")).encode()
    if len(text) > loan.header_room:
        return None
    view = memoryview(loan.buf)
    view[0:4] = MAGIC
    view[4:8] = struct.pack("<I", loan.header_room)
    view[8:8 + len(text)] = text
    view[8 + len(text):8 + loan.header_room] = b" " * (loan.header_room - len(text))
    return loan.buf
