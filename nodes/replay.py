"""replay: a camera that plays a recording into the graph.

Graph file::

    [[nodes]]
    name = "camera"
    node = "replay"
    params = { path = "recordings/paper_curved.mcap", rate = 1.0, loop = true }

Output ``frame`` (latest): the recording's depth frames (graph messages of encoding
``weldseam/frame``; ``topic`` picks one recorded topic, of any encoding, instead), or a
rosbag2 bag's PointCloud2 / depth Image frames (``topic``: which of several) with
their recorded timing divided by ``rate`` (0 = as fast as the graph takes them). Stamps,
frame_id, intrinsics and arrays are the recorded ones; ``seq`` is renumbered by the
output port like any node's. With ``restamp = true`` each frame is stamped with the time
it is sent, so the graph's end-to-end latency figures mean something.

Parameters: ``path``, ``rate`` (1), ``loop`` (false), ``start_s`` / ``end_s`` (window in
seconds from the first message), ``topic`` (default: every depth frame), ``restamp``
(false), ``start_delay_s`` (0.5: lets subscribers connect before the first frame).
A truncated file plays up to where it stops (one log line says where). When the
recording ends (without ``loop``) the node idles until the graph stops.
"""

from __future__ import annotations

import os

from weldseam.graph import FatalNodeError, Node, NodeIO


class _Stopping:
    def __init__(self, io: NodeIO):
        self.io = io

    def is_set(self) -> bool:
        return self.io.stopping


class Replay(Node):
    outputs = {"frame": "latest"}

    def __init__(self, path: str, rate: float = 1.0, loop: bool = False, start_s: float | None = None,
                 end_s: float | None = None, topic: str | None = None, restamp: bool = False,
                 start_delay_s: float = 0.5):
        super().__init__(path=path)
        from weldseam.errors import InputError
        from weldseam.recording.replay import ReplayOptions, open_playable

        try:
            self.options = ReplayOptions(rate=float(rate), loop=bool(loop), start_s=start_s, end_s=end_s,
                                         topics=None if topic is None else (topic,))
            open_playable(os.fspath(path), None if topic is None else (topic,)).close()  # refuse a bad file now
        except InputError as exc:
            raise FatalNodeError(f"replay: {exc}") from None
        self.path = os.fspath(path)
        self.topic = topic
        self.restamp = bool(restamp)
        self.start_delay_s = float(start_delay_s)
        self.sent = 0

    def _selected(self, rec):
        from weldseam.recording.reader import FRAME_ENCODING
        from weldseam.recording.replay import graph_messages

        for m in graph_messages(rec, self.options):
            if self.topic is not None or m.graph_encoding == FRAME_ENCODING:
                yield m

    def run(self, io: NodeIO) -> None:
        from weldseam.graph.message import MessageError
        from weldseam.recording.replay import open_playable, paced

        if io.wait(self.start_delay_s):
            return
        stopping = _Stopping(io)
        rec = open_playable(self.path, None if self.topic is None else (self.topic,))
        try:
            while not io.stopping:
                before = self.sent
                for m, _late in paced(self._selected(rec), self.options.rate, stopping, sleep=io.wait):
                    try:
                        msg = m.graph_message(copy=True)
                    except MessageError as exc:
                        io.log(f"skipped a damaged message on {m.topic} ({exc})")
                        continue
                    if self.restamp:
                        msg.stamp = io.now_ns()
                    io.send("frame", msg)
                    self.sent += 1
                if rec.truncation is not None:
                    io.log(f"{self.path}: {rec.truncation.describe()}")
                if self.sent == before and not io.stopping:
                    io.log(f"{self.path}: nothing to play"
                           + (f" on topic {self.topic}" if self.topic else " (no weldseam/frame messages)"))
                    break
                if not self.options.loop:
                    io.log(f"{self.path}: played {self.sent} frames")
                    break
        finally:
            rec.close()
        while not io.wait(3600):  # a finished source idles until the graph stops
            pass
