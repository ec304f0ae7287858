"""ROS 2 camera messages (already CDR-decoded by rosbags) as weldseam frames.

- ``sensor_msgs/msg/PointCloud2``: any field layout whose ``x``, ``y``, ``z`` are FLOAT32
  (or FLOAT64) scalars, with padding between fields, at the end of a point and at the end
  of a row (``row_step > width * point_step``), either byte order (``is_bigendian``).
  ``height > 1`` is an organized ``H x W`` cloud; NaN points (``is_dense`` false) stay NaN.
  A ``rgb``/``rgba`` field (PCL's packed float32 or uint32) becomes the frame's colours.
- ``sensor_msgs/msg/Image``: ``16UC1``/``mono16`` (millimetres, 0 = no return) or
  ``32FC1`` (metres), any ``step`` >= ``width * bytes per pixel``, either byte order,
  back-projected with the ``K`` of its ``sensor_msgs/msg/CameraInfo`` (distortion is
  not applied: weldseam treats depth images as rectified, as a depth camera's
  registered depth stream is).

Every problem is an :class:`InputError` naming the topic and what is wrong.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.errors import InputError

# sensor_msgs/msg/PointField datatypes (not Foxglove's NumericType codes)
POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
FRAME_TYPES = (POINTCLOUD2, IMAGE)

DEPTH_ENCODINGS = {"16UC1": ("u2", 0.001), "mono16": ("u2", 0.001), "32FC1": ("f4", 1.0)}


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _field_dtype(msg: Any, topic: str) -> tuple[np.dtype, list[str]]:
    """A structured dtype over one point (``point_step`` bytes) holding the fields we use."""
    order = ">" if msg.is_bigendian else "<"
    fields = {f.name: f for f in msg.fields}
    names, formats, offsets = [], [], []
    for axis in "xyz":
        f = fields.get(axis)
        if f is None:
            have = " ".join(fields) or "none"
            raise InputError(f"{topic}: PointCloud2 has no {axis!r} field (fields: {have})")
        code = POINT_FIELD_TYPES.get(int(f.datatype))
        if code not in ("f4", "f8") or int(f.count) != 1:
            raise InputError(f"{topic}: PointCloud2 field {axis!r} must be one FLOAT32 or FLOAT64, "
                             f"got datatype {f.datatype} x {f.count}")
        names.append(axis)
        formats.append(order + code)
        offsets.append(int(f.offset))
    color = fields.get("rgb") or fields.get("rgba")
    if color is not None and int(color.count) == 1 and POINT_FIELD_TYPES.get(int(color.datatype)) in ("f4", "u4"):
        names.append("rgb")
        formats.append(order + "u4")
        offsets.append(int(color.offset))
    for name, fmt, off in zip(names, formats, offsets):
        if off < 0 or off + np.dtype(fmt).itemsize > int(msg.point_step):
            raise InputError(f"{topic}: PointCloud2 field {name!r} at offset {off} lies outside "
                             f"point_step {msg.point_step}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)})
    return dtype, [f.name for f in msg.fields]


def pointcloud2_frame(msg: Any, topic: str) -> Frame:
    """A ``sensor_msgs/msg/PointCloud2`` as a frame (organized when ``height > 1``)."""
    h, w, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    if h <= 0 or w <= 0:
        raise InputError(f"{topic}: PointCloud2 is empty ({w} x {h})")
    dtype, field_names = _field_dtype(msg, topic)
    if row_step < w * step:
        raise InputError(f"{topic}: PointCloud2 row_step {row_step} is less than width {w} x point_step {step}")
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < (h - 1) * row_step + w * step:
        raise InputError(f"{topic}: PointCloud2 data holds {data.size} bytes, {h} rows of {row_step} need "
                         f"{(h - 1) * row_step + w * step}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, w * step), strides=(row_step, 1))
    points = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    xyz = np.stack([points[a].astype(np.float32) for a in "xyz"], axis=-1)
    colors = None
    if "rgb" in points.dtype.names:
        packed = points["rgb"].astype(np.uint32)
        colors = np.stack([(packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF], axis=-1).astype(np.uint8)
    if h == 1:
        xyz = xyz.reshape(-1, 3)
        colors = None if colors is None else colors.reshape(-1, 3)
    frame = Frame(points=xyz, colors=colors, stamp=stamp_ns(msg.header), frame_id=msg.header.frame_id or "camera")
    frame.meta.update({"format": "rosbag2", "encoding": "sensor_msgs/msg/PointCloud2", "fields": field_names,
                       "topic": topic})
    return frame


def camera_info_intrinsics(info: Any, topic: str) -> CameraIntrinsics:
    k = np.asarray(info.k, dtype=np.float64).reshape(-1)
    if k.size != 9:
        raise InputError(f"{topic}: CameraInfo K has {k.size} entries, not 9")
    return CameraIntrinsics(int(info.width), int(info.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))


def image_frame(msg: Any, topic: str, intrinsics: CameraIntrinsics | None, info_topic: str | None) -> Frame:
    """A depth ``sensor_msgs/msg/Image`` back-projected with its camera's intrinsics."""
    enc = DEPTH_ENCODINGS.get(msg.encoding)
    if enc is None:
        raise InputError(f"{topic}: Image encoding {msg.encoding!r} is not a depth image "
                         f"(expected {', '.join(DEPTH_ENCODINGS)})")
    if intrinsics is None:
        raise InputError(f"{topic}: depth Image without a sensor_msgs/msg/CameraInfo to back-project it "
                         f"(the bag has none)")
    code, scale = enc
    dtype = np.dtype((">" if msg.is_bigendian else "<") + code)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise InputError(f"{topic}: Image is empty ({w} x {h})")
    if step < w * dtype.itemsize:
        raise InputError(f"{topic}: Image step {step} is less than width {w} x {dtype.itemsize} bytes")
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < (h - 1) * step + w * dtype.itemsize:
        raise InputError(f"{topic}: Image data holds {data.size} bytes, {h} rows of step {step} need more")
    if (w, h) != (intrinsics.width, intrinsics.height):
        raise InputError(f"{topic}: Image is {w} x {h} but its CameraInfo ({info_topic}) is for "
                         f"{intrinsics.width} x {intrinsics.height}")
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, w * dtype.itemsize), strides=(step, 1))
    depth = np.ascontiguousarray(rows).view(dtype).reshape(h, w).astype(dtype.newbyteorder("="))
    frame = Frame.from_depth(depth, intrinsics, scale, stamp=stamp_ns(msg.header),
                             frame_id=msg.header.frame_id or "camera")
    frame.meta.update({"format": "rosbag2", "encoding": f"sensor_msgs/msg/Image {msg.encoding}", "topic": topic,
                       "camera_info_topic": info_topic})
    return frame
