"""ROS 2 messages and bags built with rosbags and NumPy alone (no weldseam code), as test oracles."""

from __future__ import annotations

import numpy as np

FLOAT32, UINT8, UINT16, UINT32 = 7, 2, 4, 6  # sensor_msgs/msg/PointField datatypes


def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def header(stamp_ns: int, frame_id: str = "camera"):
    t = typestore().types
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                                          nanosec=stamp_ns % 10**9),
                                    frame_id=frame_id)


def pointcloud2(points: np.ndarray, *, offsets=(0, 4, 8), point_step: int = 12, row_pad: int = 0,
                big_endian: bool = False, extra_fields=(), stamp_ns: int = 1_000_000_000, frame_id: str = "camera"):
    """A PointCloud2 of ``points`` (H x W x 3, or N x 3 for height 1) with x, y, z float32 at
    ``offsets`` inside ``point_step`` bytes, ``row_pad`` bytes after each row, and
    ``extra_fields`` ((name, offset, datatype, value)) filled with ``value``."""
    t = typestore().types
    pts = points if points.ndim == 3 else points[None]
    h, w = pts.shape[:2]
    order = ">" if big_endian else "<"
    codes = {FLOAT32: "f4", UINT8: "u1", UINT16: "u2", UINT32: "u4"}
    names = ["x", "y", "z"] + [f[0] for f in extra_fields]
    formats = [order + "f4"] * 3 + [order + codes[f[2]] for f in extra_fields]
    offs = list(offsets) + [f[1] for f in extra_fields]
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offs, "itemsize": point_step})
    cells = np.zeros((h, w), dtype=dtype)
    for i, a in enumerate("xyz"):
        cells[a] = pts[..., i]
    for name, _, _, value in extra_fields:
        cells[name] = value
    rows = np.zeros((h, w * point_step + row_pad), dtype=np.uint8)
    rows[:, :w * point_step] = cells.view(np.uint8).reshape(h, -1)
    fields = [t["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=dt, count=1)
              for n, o, dt in zip(names, offs, [FLOAT32] * 3 + [f[2] for f in extra_fields])]
    return t["sensor_msgs/msg/PointCloud2"](
        header=header(stamp_ns, frame_id), height=h, width=w, fields=fields, is_bigendian=big_endian,
        point_step=point_step, row_step=w * point_step + row_pad, data=rows.reshape(-1),
        is_dense=bool(np.isfinite(pts).all()))


def depth_image(depth: np.ndarray, encoding: str, *, row_pad: int = 0, big_endian: bool = False,
                stamp_ns: int = 1_000_000_000, frame_id: str = "camera"):
    t = typestore().types
    h, w = depth.shape
    a = depth.astype((">" if big_endian else "<") + ("u2" if encoding == "16UC1" else "f4"))
    rows = np.zeros((h, w * a.itemsize + row_pad), dtype=np.uint8)
    rows[:, :w * a.itemsize] = a.view(np.uint8).reshape(h, -1)
    return t["sensor_msgs/msg/Image"](header=header(stamp_ns, frame_id), height=h, width=w, encoding=encoding,
                                      is_bigendian=int(big_endian), step=w * a.itemsize + row_pad,
                                      data=rows.reshape(-1))


def camera_info(width: int, height: int, fx: float, fy: float, cx: float, cy: float, *, stamp_ns=1_000_000_000):
    t = typestore().types
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    p = np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return t["sensor_msgs/msg/CameraInfo"](header=header(stamp_ns), height=height, width=width,
                                           distortion_model="plumb_bob", d=np.zeros(5), k=k, r=np.eye(3).reshape(-1),
                                           p=p, binning_x=0, binning_y=0, roi=roi)


def string(text: str):
    return typestore().types["std_msgs/msg/String"](data=text)


def write_bag(folder, messages) -> None:
    """A rosbag2 folder bag (MCAP storage) written by rosbags: ``messages`` are
    (topic, log_time_ns, message) in the order to write."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore()
    with Writer(folder, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, log_time, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
            w.write(conns[topic], log_time, ts.serialize_cdr(msg, msg.__msgtype__))


def back_project(depth_m: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The pinhole model written out pixel by pixel (float64), NaN where depth is 0."""
    h, w = depth_m.shape
    out = np.full((h, w, 3), np.nan)
    for v in range(h):
        for u in range(w):
            z = float(depth_m[v, u])
            if z > 0:
                out[v, u] = ((u - cx) * z / fx, (v - cy) * z / fy, z)
    return out
