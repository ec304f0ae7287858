"""Depth frames of a rosbag2 bag: which topic holds them, and each one as a weldseam frame.

A frame topic is a ``sensor_msgs/msg/PointCloud2`` topic, or a ``sensor_msgs/msg/Image``
topic whose first message is a depth image (``16UC1``, ``mono16``, ``32FC1``; colour
images are not frames). With several, the caller must choose (``--topic``), unless the
bag's ``custom_data`` names one (``weldseam.frame_topic``, as ``--profile ros2`` writes). A depth
image is paired with the ``sensor_msgs/msg/CameraInfo`` published beside it (the ROS
convention: ``.../image_rect_raw`` and ``.../camera_info`` in one namespace), or the
bag's only CameraInfo topic; each image uses the latest CameraInfo logged before it
(the first one when the image comes first).
"""

from __future__ import annotations

import os
import posixpath
from typing import Iterator

from weldseam.cloud.frame import Frame
from weldseam.errors import InputError
from weldseam.recording import ros2_decode as dec
from weldseam.recording.ros2_bag import Ros2Bag


def frame_topics(bag: Ros2Bag) -> dict[str, str]:
    """Topics holding depth frames -> their ROS type."""
    out = {}
    for topic, msgtype in bag.topics().items():
        if msgtype == dec.POINTCLOUD2:
            out[topic] = msgtype
        elif msgtype == dec.IMAGE:
            first = next(bag.messages([topic]), None)
            if first is not None and first.decode().encoding in dec.DEPTH_ENCODINGS:
                out[topic] = msgtype
    return out


def choose_frame_topic(bag: Ros2Bag, topic: str | None = None) -> str:
    """The frame topic to read: ``topic`` if given (and valid), else the only one."""
    topics = bag.topics()
    if topic is not None:
        if topic not in topics:
            raise InputError(f"no topic {topic} in the bag; topics found: {bag.describe_topics()}", bag.path)
        if topics[topic] not in dec.FRAME_TYPES:
            raise InputError(f"topic {topic} is {topics[topic]}, not a PointCloud2 or depth Image", bag.path)
        return topic
    found = frame_topics(bag)
    if not found:
        raise InputError(f"no PointCloud2 or depth Image topic; topics found: {bag.describe_topics()}", bag.path)
    if len(found) > 1:
        named = bag.custom_data().get("weldseam.frame_topic")  # a bag weldseam recorded says which
        if named in found:
            return named
        raise InputError(f"{len(found)} topics hold frames ({', '.join(found)}); choose one with --topic", bag.path)
    return next(iter(found))


def camera_info_topic(bag: Ros2Bag, image_topic: str) -> str | None:
    infos = [t for t, ty in bag.topics().items() if ty == dec.CAMERA_INFO]
    beside = posixpath.join(posixpath.dirname(image_topic), "camera_info")
    if beside in infos:
        return beside
    if len(infos) == 1:
        return infos[0]
    if infos:
        raise InputError(f"{len(infos)} CameraInfo topics and none beside {image_topic} ({beside}); "
                         f"cannot tell which camera took the images", bag.path)
    return None


def iter_bag_frames(bag: Ros2Bag, topic: str | None = None) -> Iterator[tuple[int, int, Frame]]:
    """``(index, log_time, frame)`` for every frame on the chosen topic, in log-time order.
    A message that cannot be read is an :class:`InputError` naming the bag and the topic."""
    try:
        yield from _frames(bag, topic)
    except InputError as exc:
        if exc.path is None:
            raise InputError(exc.message, bag.path) from None
        raise


def _frames(bag: Ros2Bag, topic: str | None) -> Iterator[tuple[int, int, Frame]]:
    topic = choose_frame_topic(bag, topic)
    msgtype = bag.topics()[topic]
    if msgtype == dec.POINTCLOUD2:
        for i, m in enumerate(bag.messages([topic])):
            yield i, m.log_time, dec.pointcloud2_frame(m.decode(), topic)
        return
    info_topic = camera_info_topic(bag, topic)
    intrinsics = None
    if info_topic is not None:
        first = next(bag.messages([info_topic]), None)
        intrinsics = None if first is None else dec.camera_info_intrinsics(first.decode(), info_topic)
    i = 0
    for m in bag.messages([topic] + ([info_topic] if info_topic else [])):
        if m.topic == info_topic:
            intrinsics = dec.camera_info_intrinsics(m.decode(), info_topic)
            continue
        yield i, m.log_time, dec.image_frame(m.decode(), topic, intrinsics, info_topic)
        i += 1


def read_bag_frame(path: str | os.PathLike, index: int = 0, topic: str | None = None) -> Frame:
    """The ``index``-th frame of the bag's frame topic (``topic`` chooses among several)."""
    path = os.fspath(path)
    if index < 0:
        raise InputError(f"frame index must be >= 0, got {index}", path)
    bag = Ros2Bag(path)
    count = 0
    chosen = choose_frame_topic(bag, topic)
    for i, log_time, frame in iter_bag_frames(bag, chosen):
        if i == index:
            frame.meta.update({"log_time": log_time, "frame_index": index, "path": path})
            return frame
        count = i + 1
    cut = "; ".join(bag.truncations)
    detail = f" before it stops ({cut})" if cut else ""
    raise InputError(f"frame {index} out of range: topic {chosen} holds {count} frames"
                     + (f" (0..{count - 1})" if count else "") + detail, path)
