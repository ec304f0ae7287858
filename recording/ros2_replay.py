"""A rosbag2 bag's frames as something :class:`weldseam.recording.replay.Replayer` plays.

The frames of the bag's frame topic (see :mod:`~weldseam.recording.ros2_frames`) become
``weldseam/frame`` graph messages on ``/camera/frame`` (key ``weldseam/<cell>/camera/frame``,
where the seam node listens), at their bag log times. ``seq`` counts the frames; stamp
and frame_id are the ROS header's; an organized PointCloud2 without intrinsics gets them
estimated from its pixel grid (as ``weldseam extract`` does).
"""

from __future__ import annotations

import os
from typing import Iterable, Iterator

from weldseam.cloud.frame import CameraIntrinsics
from weldseam.recording import schemas
from weldseam.recording.reader import FRAME_ENCODING, RecordedMessage
from weldseam.recording.ros2_bag import Ros2Bag
from weldseam.recording.ros2_frames import choose_frame_topic, iter_bag_frames

FRAME_TOPIC = "/camera/frame"
FRAME_KEY = "camera/frame"


class _Cut:
    def __init__(self, text: str):
        self.text = text

    def describe(self) -> str:
        return self.text


class BagFrames:
    """The frames of ``path`` (one topic: ``topic`` or the bag's only frame topic)."""

    indexed = False

    def __init__(self, path: str | os.PathLike, topic: str | None = None):
        from mcap.records import Channel, Schema

        self.path = os.fspath(path)
        self.bag = Ros2Bag(self.path)
        self.topic = choose_frame_topic(self.bag, topic)
        self.truncation: _Cut | None = None
        self._schema = Schema(id=1, name=FRAME_ENCODING, encoding=schemas.GRAPH_SCHEMA_ENCODING, data=b"")
        self._channel = Channel(id=1, schema_id=1, topic=FRAME_TOPIC, message_encoding=schemas.GRAPH_MESSAGE_ENCODING,
                                metadata={schemas.META_KEY: FRAME_KEY, "ros2.topic": self.topic})

    def keys(self, cell: str) -> list[str]:
        return [f"{schemas.key_prefix(cell)}/{FRAME_KEY}"]

    def metadata(self) -> dict:
        return {}

    def messages(self, topics: Iterable[str] | None = None, *, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[RecordedMessage]:
        """Frames in log-time order (``topics`` was settled when the bag was opened)."""
        from weldseam.graph.message import encode, frame_to_message

        self.truncation = None
        for i, log_time, frame in iter_bag_frames(self.bag, self.topic):
            if (start_ns is not None and log_time < start_ns) or (end_ns is not None and log_time >= end_ns):
                continue
            if frame.organized and frame.intrinsics is None:
                frame.intrinsics = CameraIntrinsics.estimate(frame.points)
            frame.seq = i
            yield RecordedMessage(FRAME_TOPIC, log_time, log_time, i, encode(frame_to_message(frame)),
                                  self._channel, self._schema)
        if self.bag.truncations:
            self.truncation = _Cut("; ".join(self.bag.truncations))

    def warn_if_truncated(self, stream=None) -> bool:
        return self.bag.warn_if_truncated(stream)

    def close(self) -> None:
        pass
