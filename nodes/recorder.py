"""recorder: write the messages of its inputs to an MCAP file, as ``weldseam record`` does.

Graph file::

    [[nodes]]
    name = "rec"
    node = "recorder"
    params = { path = "runs/cell-{time}.mcap" }
    inputs = { frame = "camera", seam = "seam", state = { from = "robot/state", qos = "latest" } }

Inputs (all optional, ``reliable`` unless the graph file says ``latest``): ``frame``,
``seam``, ``seam_robot``, ``state``, ``command`` and ``in1`` .. ``in4``. Each message is
recorded on the topic of the key it came from (``weldseam/<cell>/camera/frame`` ->
``/camera/frame``; the port's name for a wildcard key) with its Foxglove views, so the
file replays and opens in Foxglove exactly like one from ``weldseam record``. A
``reliable`` input records every message (a slow disk makes the publisher wait); a
``latest`` one never holds the graph back and may skip frames instead.

Parameters: ``path`` (``{time}`` becomes the UTC start time; an existing file is never
overwritten: ``-1``, ``-2`` ... is added, so a restarted recorder starts a new file),
``views`` (default true), ``cloud_stride`` (2), ``cloud_rate_hz`` (10), ``chunk_size``
(1 MiB), ``compression`` ("zstd"), ``flush_interval_s`` (1: what a crash can lose),
``profile`` ("foxglove"; "ros2": ``path`` names a new rosbag2 bag folder of standard ROS 2
messages, as ``weldseam record --profile ros2`` writes).
"""

from __future__ import annotations

import os
import time

from weldseam.graph import FatalNodeError, Node, NodeIO
from weldseam.recording.schemas import TAP_PORTS, tap_topic


def fresh_path(template: str) -> str:
    """``template`` with ``{time}`` filled in, made unique by a ``-N`` suffix if it exists."""
    path = template.replace("{time}", time.strftime("%Y%m%d-%H%M%S", time.gmtime()))
    base, ext = os.path.splitext(path)
    n = 0
    while os.path.exists(path):
        n += 1
        path = f"{base}-{n}{ext}"
    return path


class Recorder(Node):
    inputs = {port: "reliable" for port in TAP_PORTS}
    optional_inputs = TAP_PORTS

    def __init__(self, path: str, views: bool = True, cloud_stride: int = 2, cloud_rate_hz: float | None = 10.0,
                 chunk_size: int = 1 << 20, compression: str = "zstd", flush_interval_s: float = 1.0,
                 profile: str = "foxglove"):
        super().__init__(path=path)
        if profile not in ("foxglove", "ros2"):
            raise FatalNodeError(f"recorder: profile {profile!r} (choose foxglove or ros2)")
        self.profile = profile
        from weldseam.recording.views import ViewOptions
        from weldseam.recording.writer import COMPRESSIONS

        if compression not in COMPRESSIONS:
            raise FatalNodeError(f"recorder: compression {compression!r} (choose from {', '.join(COMPRESSIONS)})")
        if not (chunk_size > 0 and flush_interval_s > 0):
            raise FatalNodeError("recorder: chunk_size and flush_interval_s must be > 0")
        try:
            self.view_options = ViewOptions(cloud_stride=int(cloud_stride), cloud_max_rate_hz=cloud_rate_hz) \
                if views else None
        except ValueError as exc:
            raise FatalNodeError(f"recorder: {exc}") from None
        self.template = path
        self.chunk_size, self.compression, self.flush_interval_s = int(chunk_size), compression, float(flush_interval_s)
        self.writer = None
        self.path: str | None = None
        self.topics: dict[str, tuple[str, dict[str, str]]] = {}

    def start(self, io: NodeIO) -> None:
        from weldseam.recording.writer import RecordingWriter

        keys = {p: v["key"] for p, v in io.stats(drain=False)["inputs"].items()}
        if not keys:
            raise FatalNodeError("recorder: no input connected (connect frame, seam, ... in the graph file)")
        self.topics = {p: tap_topic(k, p) for p, k in keys.items()}
        cells = sorted({k.split("/")[1] for k in keys.values() if k.startswith("weldseam/") and k.count("/") >= 2})
        folder = os.path.dirname(os.path.abspath(self.template))
        if not os.path.isdir(folder):
            raise FatalNodeError(f"recorder: folder {folder} does not exist")
        self.path = fresh_path(self.template)
        metadata = {"cell": cells[0] if len(cells) == 1 else ",".join(cells), "tool": "weldseam recorder node",
                    "node": io.name, "key_exprs": " ".join(keys.values()), "started_ns": str(io.now_ns())}
        try:
            if self.profile == "ros2":
                from weldseam.recording.ros2_writer import Ros2BagWriter

                self.writer = Ros2BagWriter(self.path, metadata=metadata, flush_interval_s=self.flush_interval_s)
            else:
                self.writer = RecordingWriter(self.path, chunk_size=self.chunk_size, compression=self.compression,
                                              flush_interval_s=self.flush_interval_s, views=self.view_options,
                                              metadata=metadata)
        except OSError as exc:
            raise FatalNodeError(f"recorder: cannot write {self.path} ({exc.strerror or exc})") from None
        io.log(f"recording {', '.join(t for t, _ in self.topics.values())} to {self.path}")

    def run(self, io: NodeIO) -> None:
        # Its own loop, not on_input: a quiet quarter second flushes the chunk, which
        # bounds what a crash loses even when the inputs go quiet.
        while True:
            got = io.recv(timeout=0.25)
            if got is None:
                if io.stopping:
                    return
                self.writer.maybe_flush()
                continue
            port, msg = got
            topic, meta = self.topics[port]
            self.writer.write_graph_message(topic, msg, io.now_ns(), channel_metadata=meta)

    def stop(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
