"""Graph messages as standard ROS 2 messages (rosbags message objects, ready for CDR).

Chosen, as the Foxglove views are, by what a message carries, on sub-topics of its topic:

==============================  =========================  ===================================
message holds                   sub-topic                  ROS 2 type
==============================  =========================  ===================================
``points`` (H x W x 3 / N x 3)  ``<topic>/points``         ``sensor_msgs/msg/PointCloud2``: x y z
or ``depth`` + intrinsics                                  FLOAT32 (+ PCL's packed ``rgb``), every
                                                           pixel, organized H x W, NaN = invalid
``intrinsics`` metadata         ``<topic>/camera_info``    ``sensor_msgs/msg/CameraInfo`` (K, P,
                                                           plumb_bob with D = 0: rectified)
``path`` (K x 3)                ``<topic>/path``           ``nav_msgs/msg/Path``: one pose per path
                                                           point, its x axis along ``torch_dir``
other (N, 3) float arrays       ``<topic>/<name>``         ``sensor_msgs/msg/PointCloud2`` (1 x N)
(``seam_points``, ...)
``position`` (+ ``tool_dir``),  ``<topic>/pose``           ``geometry_msgs/msg/PoseStamped`` (x axis
``pose`` or translation+rotation                           along ``tool_dir``, as the views draw it)
``joints`` (n,)                 ``<topic>/joints``         ``sensor_msgs/msg/JointState`` (``joint_1``
                                                           .. ``joint_n``, radians)
==============================  =========================  ===================================

The calibration is a static transform (:func:`calibration_tf`, ``tf2_msgs/msg/TFMessage``
on ``/tf_static``). Float32 arrays travel as float32 (PointCloud2) or exactly widened to
float64 (poses), so the numbers come back bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.graph.message import Message
from weldseam.recording.views import _is_direction, quaternion_from_matrix, quaternion_x_to
from weldseam.recording.views import _pose as carried_pose

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
PATH = "nav_msgs/msg/Path"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
TF_STATIC = "/tf_static"
FLOAT32 = 7  # sensor_msgs/msg/PointField datatype


def _types():
    from weldseam.recording.ros2_bag import typestore

    return typestore().types


def header(stamp_ns: int, frame_id: str):
    t = _types()
    stamp_ns = max(0, int(stamp_ns))
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                                                          nanosec=stamp_ns % 1_000_000_000),
                                    frame_id=frame_id)


def pointcloud2(points: np.ndarray, stamp_ns: int, frame_id: str, colors: np.ndarray | None = None):
    """x y z FLOAT32 little-endian (point_step 12, or 16 with ``rgb``); an H x W x 3 array
    stays organized (height H), N x 3 is one row."""
    t = _types()
    pts = np.asarray(points, dtype=np.float32)
    grid = pts if pts.ndim == 3 else pts.reshape(1, -1, 3)
    h, w = grid.shape[:2]
    field = t["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=4 * i, datatype=FLOAT32, count=1) for i, n in enumerate("xyz")]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint32).reshape(h, w, 3)
        packed = np.empty((h, w, 4), dtype="<u4")
        packed[..., :3] = grid.astype("<f4").view("<u4")
        packed[..., 3] = (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]
        fields.append(field(name="rgb", offset=12, datatype=FLOAT32, count=1))  # PCL packs rgb in a float32
        data, step = packed.view(np.uint8).reshape(-1), 16
    else:
        data, step = np.ascontiguousarray(grid, dtype="<f4").view(np.uint8).reshape(-1), 12
    return t["sensor_msgs/msg/PointCloud2"](
        header=header(stamp_ns, frame_id), height=h, width=w, fields=fields, is_bigendian=False,
        point_step=step, row_step=w * step, data=data, is_dense=bool(np.isfinite(grid).all()))


def camera_info(intr: dict, stamp_ns: int, frame_id: str):
    t = _types()
    fx, fy, cx, cy = (float(intr[k]) for k in ("fx", "fy", "cx", "cy"))
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return t["sensor_msgs/msg/CameraInfo"](
        header=header(stamp_ns, frame_id), height=int(intr["height"]), width=int(intr["width"]),
        distortion_model="plumb_bob", d=np.zeros(5), k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64),
        r=np.eye(3).reshape(-1), p=np.array([fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0, binning_y=0, roi=roi)


def _ros_pose(t, q):
    ty = _types()
    return ty["geometry_msgs/msg/Pose"](
        position=ty["geometry_msgs/msg/Point"](x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=ty["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def pose_stamped(t, q, stamp_ns: int, frame_id: str):
    return _types()["geometry_msgs/msg/PoseStamped"](header=header(stamp_ns, frame_id), pose=_ros_pose(t, q))


def path(points: np.ndarray, torch_dir: np.ndarray | None, stamp_ns: int, frame_id: str):
    """``nav_msgs/msg/Path``: a pose per path point; its x axis along ``torch_dir`` (identity
    where there is none), the convention of the Foxglove view's arrows."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dirs = None if torch_dir is None or np.shape(torch_dir) != np.shape(points) else \
        np.asarray(torch_dir, dtype=np.float64).reshape(-1, 3)
    poses = []
    for i, point in enumerate(p):
        q = np.array([0.0, 0.0, 0.0, 1.0])
        if dirs is not None and np.isfinite(dirs[i]).all() and np.linalg.norm(dirs[i]) > 0:
            q = quaternion_x_to(dirs[i])
        poses.append(pose_stamped(point, q, stamp_ns, frame_id))
    return _types()["nav_msgs/msg/Path"](header=header(stamp_ns, frame_id), poses=poses)


def joint_state(joints: np.ndarray, stamp_ns: int, frame_id: str):
    j = np.asarray(joints, dtype=np.float64).reshape(-1)
    return _types()["sensor_msgs/msg/JointState"](
        header=header(stamp_ns, frame_id), name=[f"joint_{i + 1}" for i in range(len(j))], position=j,
        velocity=np.zeros(0), effort=np.zeros(0))


def message_to_ros(topic: str, msg: Message) -> list[tuple[str, str, Any]]:
    """``(ros topic, ros type, message)`` for every ROS 2 message ``msg`` gives (module table)."""
    out: list[tuple[str, str, Any]] = []
    stamp, fid = msg.stamp, msg.frame_id
    intr = msg.meta.get("intrinsics")
    points = msg.arrays.get("points")
    if points is None and msg.arrays.get("depth") is not None and isinstance(intr, dict):
        from weldseam.graph.message import message_to_frame

        points = message_to_frame(msg).points
    if points is not None and points.shape[-1:] == (3,) and points.ndim in (2, 3):
        colors = msg.arrays.get("colors")
        colors = colors if colors is not None and colors.shape == points.shape else None
        out.append((f"{topic}/points", POINTCLOUD2, pointcloud2(points, stamp, fid, colors)))
    if isinstance(intr, dict):
        out.append((f"{topic}/camera_info", CAMERA_INFO, camera_info(intr, stamp, fid)))
    for name, a in msg.arrays.items():
        if name in ("points", "depth", "colors", "pose", "translation", "rotation") or _is_direction(name):
            continue
        if a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind == "f":
            if name == "path":
                out.append((f"{topic}/path", PATH, path(a, msg.arrays.get("torch_dir"), stamp, fid)))
            else:
                out.append((f"{topic}/{name}", POINTCLOUD2, pointcloud2(a, stamp, fid)))
    pose = carried_pose(msg)
    if pose is not None:
        out.append((f"{topic}/pose", POSE_STAMPED, pose_stamped(*pose, stamp, fid)))
    joints = msg.arrays.get("joints")
    if joints is not None and joints.ndim == 1 and joints.dtype.kind == "f":
        out.append((f"{topic}/joints", JOINT_STATE, joint_state(joints, stamp, fid)))
    return out


def calibration_tf(model: Any, stamp_ns: int, *, parent: str = "robot_base", child: str = "camera"):
    """``tf2_msgs/msg/TFMessage`` with the camera's pose in the robot base frame, and the
    RMS (m) by which that rigid transform misses the model over its calibrated volume.

    The transform is the best rigid fit (Kabsch, no scale) of the model's own mapping of
    a 10 x 10 x 10 grid over the volume it was calibrated in (``meta.domain``; 0.3-1.5 m in
    front of the camera when it has none): exact for a rigid model, the nearest rigid
    motion for an affine, similarity or MLP model (TF cannot carry more).
    """
    cam = _calibrated_grid(model)
    rob = np.asarray(model.apply(cam), dtype=np.float64)
    ca, ra = cam.mean(axis=0), rob.mean(axis=0)
    u, _, vt = np.linalg.svd((cam - ca).T @ (rob - ra))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    trans = ra - rot @ ca
    rms = float(np.sqrt(np.mean(np.sum((cam @ rot.T + trans - rob) ** 2, axis=1))))
    t = _types()
    q = quaternion_from_matrix(rot)
    tf = t["geometry_msgs/msg/TransformStamped"](
        header=header(stamp_ns, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=float(trans[0]), y=float(trans[1]), z=float(trans[2])),
            rotation=t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))
    return t["tf2_msgs/msg/TFMessage"](transforms=[tf]), rms


def _calibrated_grid(model: Any) -> np.ndarray:
    lo, hi = np.array([-0.4, -0.3, 0.3]), np.array([0.4, 0.3, 1.5])
    dom = getattr(model, "meta", {}).get("domain")
    if isinstance(dom, dict) and "camera_min" in dom and "camera_max" in dom:
        lo, hi = np.asarray(dom["camera_min"], dtype=np.float64), np.asarray(dom["camera_max"], dtype=np.float64)
    axes = [np.linspace(a, b, 10) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
