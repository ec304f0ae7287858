"""Write a rosbag2 bag (``weldseam record --profile ros2``): a folder, as ``ros2 bag record`` makes.

The folder holds one MCAP file (profile ``ros2``, schemas ``ros2msg`` with the full
message definitions, messages ``cdr``) and ``metadata.yaml`` (rosbag2 version 8, with
RIHS01 type hashes and QoS per topic), both written by rosbags' rosbag2 writer; the
messages are the standard ROS 2 types of :mod:`~weldseam.recording.ros2_encode`. Graph
bytes themselves are not kept (a ROS 2 tool could not read them): record the Foxglove
profile as well for a bit-exact replay into the graph.

A chunk is closed (and handed to the OS) when it reaches 1 MiB or has been open for
``flush_interval_s``. ``metadata.yaml`` is written when the bag is closed, as rosbag2
does: a recorder killed with SIGKILL leaves the MCAP file's closed chunks and no
metadata; ``ros2 bag reindex`` rebuilds it, and weldseam reads the MCAP file alone.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

from weldseam.errors import InputError
from weldseam.graph.message import Message, MessageError, decode
from weldseam.recording import ros2_encode as enc
from weldseam.recording.writer import RecordingWriter

ROSBAG2_VERSION = 8  # what Jazzy's rosbag2 writes
FRAME_TOPIC_KEY = "weldseam.frame_topic"  # custom_data: the topic weldseam reads frames from


def _qos(transient_local: bool = False):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=1 if transient_local else 10,
               reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=zero,
               avoid_ros_namespace_conventions=False)


class Ros2BagWriter:
    """A rosbag2 folder being written; the same ``write_graph_*`` calls as :class:`RecordingWriter`."""

    def __init__(self, folder: str | os.PathLike, *, metadata: dict[str, str] | None = None,
                 flush_interval_s: float | None = 1.0):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.folder = os.fspath(folder)
        if os.path.exists(self.folder):
            raise InputError("already exists (a ROS 2 bag is a new folder, as ros2 bag record -o makes)",
                             self.folder)
        self._writer = Writer(self.folder, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._custom: dict[str, str] = {}
        for k, v in (metadata or {}).items():
            self._writer.set_custom_data(f"weldseam.{k}", str(v))
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self._failed: set[str] = set()
        self._closed = False
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._chunk_opened_ns: int | None = None
        self.message_count = 0

    def write_ros(self, topic: str, msgtype: str, message: Any, log_time: int) -> None:
        from weldseam.recording.ros2_bag import typestore

        if self._closed:
            raise ValueError("bag is closed")
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=typestore(), offered_qos_profiles=[_qos(topic == enc.TF_STATIC)])
        self._writer.write(conn, int(log_time), typestore().serialize_cdr(message, msgtype))
        self.message_count += 1
        if self._chunk_opened_ns is None:
            self._chunk_opened_ns = time.monotonic_ns()

    def write_graph_message(self, topic: str, msg: Message, log_time: int | None = None, *,
                            channel_metadata: dict[str, str] | None = None) -> None:
        """The ROS 2 messages of ``msg`` (``log_time`` defaults to its stamp)."""
        log_time = msg.stamp if log_time is None else log_time
        try:
            converted = enc.message_to_ros(topic, msg)
        except Exception as exc:  # one message we cannot convert must not end the recording
            if topic not in self._failed:
                self._failed.add(topic)
                sys.stderr.write(f"warning: {topic}: not recorded as ROS 2 ({type(exc).__name__}: {exc})\n")
            return
        for ros_topic, msgtype, message in converted:
            if msgtype == enc.POINTCLOUD2 and ros_topic.endswith("/points") and FRAME_TOPIC_KEY not in self._custom:
                # the camera's clouds, among the other PointCloud2 topics (seam points): what extract reads
                self._custom[FRAME_TOPIC_KEY] = ros_topic
                self._writer.set_custom_data(FRAME_TOPIC_KEY, ros_topic)
            self.write_ros(ros_topic, msgtype, message, log_time)

    def write_graph_bytes(self, topic: str, data: bytes | memoryview, log_time: int, *,
                          publish_time: int | None = None, channel_metadata: dict[str, str] | None = None,
                          msg: Message | None = None) -> None:
        if msg is None:
            try:
                msg = decode(data)
            except MessageError:
                return  # not a graph message: nothing a ROS 2 type could hold
        self.write_graph_message(topic, msg, log_time)
        self.maybe_flush()

    def write_calibration(self, model: Any, log_time: int) -> float:
        """The calibration as ``/tf_static`` (``robot_base`` -> ``camera``); returns the RMS (m)
        by which that rigid transform misses the model."""
        tf, rms = enc.calibration_tf(model, log_time)
        self.write_ros(enc.TF_STATIC, enc.TF_MESSAGE, tf, log_time)
        return rms

    # the MCAP writer's rule (close a chunk older than flush_interval_s), kept in one place
    maybe_flush = RecordingWriter.maybe_flush

    def flush(self) -> None:
        """Close the open chunk and hand the file to the OS. rosbags closes chunks only by
        size, so this reaches into its MCAP storage writer; without one it does nothing."""
        storage = getattr(self._writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and getattr(chunk, "msgs", None) and hasattr(storage, "close_chunk"):
            storage.close_chunk()
            storage.bio.flush()
        self._chunk_opened_ns = None

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        self._writer.close()

    def __enter__(self) -> "Ros2BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
