"""MCAP recording and replay of the graph, and its live view in Foxglove.

    from weldseam.recording import RecordingWriter, Recording, read_depth_frame

A recording keeps every graph message twice: its exact bytes on a *graph channel*
(replayed bit for bit) and as Foxglove well-known messages on *view channels*
(``foxglove.RawImage``, ``PointCloud``, ``SceneUpdate``, ``PoseInFrame``,
``FrameTransform``; see :mod:`weldseam.recording.views`). Modules, one concern each:

- :mod:`~weldseam.recording.schemas`: topic names, encodings, the graph schema
- :mod:`~weldseam.recording.views`: graph message -> Foxglove messages
- :mod:`~weldseam.recording.writer`: ``RecordingWriter`` (chunked, indexed, crash-tolerant)
- :mod:`~weldseam.recording.reader`: ``Recording``, ``read_depth_frame`` (copes with cut files)
- :mod:`~weldseam.recording.info`: ``describe_recording``, ``format_recording``
- :mod:`~weldseam.recording.record` / :mod:`~weldseam.recording.replay`: Zenoh tap and player
- :mod:`~weldseam.recording.live`: Foxglove WebSocket server, Zenoh bridge, ``weldseam run --foxglove``
- ROS 2: :mod:`~weldseam.recording.ros2_bag` (reading rosbag2 bags), ``ros2_decode`` (ROS camera
  messages -> frames), ``ros2_frames`` (a bag's frame topic), ``ros2_info``, ``ros2_replay``,
  ``ros2_encode`` (graph messages -> ROS messages), ``ros2_writer`` (``--profile ros2``),
  ``rmw_zenoh`` (rmw_zenoh's keys, tokens and attachments)

Names load on first use (PEP 562), so ``weldseam --help`` pays for none of them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from weldseam.lazy import lazy_exports

_EXPORTS = {
    "weldseam.recording.views": ("View", "ViewOptions", "Viewer", "message_views"),
    "weldseam.recording.writer": ("RecordingWriter",),
    "weldseam.recording.reader": ("RecordedMessage", "Recording", "Truncation", "iter_frames", "open_recording",
                                  "read_depth_frame"),
    "weldseam.recording.info": ("describe_recording", "format_recording"),
    "weldseam.recording.record": ("Recorder", "RecordStats"),
    "weldseam.recording.replay": ("ReplayOptions", "ReplayStats", "Replayer"),
    "weldseam.recording.live": ("FoxgloveLive", "GraphViewer", "ZenohFoxgloveBridge"),
    "weldseam.recording.ros2_bag": ("Ros2Bag", "is_ros2_bag"),
    "weldseam.recording._zenoh": ("open_session", "session_config"),
    "weldseam.recording.ros2_frames": ("read_bag_frame",),
    "weldseam.recording.ros2_info": ("describe_bag", "format_bag"),
    "weldseam.recording.ros2_writer": ("Ros2BagWriter",),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)


if TYPE_CHECKING:  # for type checkers and IDEs
    from weldseam.recording.info import describe_recording, format_recording  # noqa: F401
    from weldseam.recording.live import FoxgloveLive, GraphViewer, ZenohFoxgloveBridge  # noqa: F401
    from weldseam.recording.reader import (RecordedMessage, Recording, Truncation, iter_frames,  # noqa: F401
                                           open_recording, read_depth_frame)
    from weldseam.recording.record import Recorder, RecordStats  # noqa: F401
    from weldseam.recording.replay import ReplayOptions, ReplayStats, Replayer  # noqa: F401
    from weldseam.recording.views import View, ViewOptions, Viewer, message_views  # noqa: F401
    from weldseam.recording.writer import RecordingWriter  # noqa: F401
    from weldseam.recording.ros2_bag import Ros2Bag, is_ros2_bag  # noqa: F401
    from weldseam.recording.ros2_frames import read_bag_frame  # noqa: F401
    from weldseam.recording.ros2_info import describe_bag, format_bag  # noqa: F401
    from weldseam.recording.ros2_writer import Ros2BagWriter  # noqa: F401
