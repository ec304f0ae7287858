"""Graph nodes for the liveness tests (imported by node processes: tests/ on PYTHONPATH)."""

from __future__ import annotations

import numpy as np

from weldseam.graph import Message, Node, NodeIO


class StraightSeamSource(Node):
    """A calibrated straight seam in the robot base frame, ``rate_hz`` times a second, forever."""

    outputs = {"seam": "reliable"}

    def __init__(self, rate_hz: float = 10.0):
        super().__init__()
        self.period = 1.0 / float(rate_hz)

    def run(self, io: NodeIO) -> None:
        t = np.linspace(0.0, 1.0, 81)
        path = np.stack([0.40 + 0.08 * t, np.full_like(t, -0.10), np.full_like(t, 0.03)], axis=1)
        while not io.wait(self.period):
            io.send("seam", Message("weldseam/seam", stamp=io.now_ns(), frame_id="robot_base",
                                    arrays={"path": path},
                                    meta={"status": "ok", "calibration": {"valid": True}}))


class SeamOnFrames(Node):
    """The seam node's stand-in: one calibrated straight seam (robot base frame) per frame in,
    stamped with the frame's capture time (what the real pipeline and calibration hand on)."""

    inputs = {"frame": "latest"}
    outputs = {"seam": "reliable"}

    def __init__(self, x0: float = 0.35, x1: float = 0.55):
        super().__init__()
        t = np.linspace(0.0, 1.0, 101)
        self.path = np.stack([x0 + (x1 - x0) * t, np.full_like(t, -0.10), np.full_like(t, 0.03)], axis=1)

    def on_input(self, port: str, msg: Message, io: NodeIO) -> None:
        io.send("seam", Message("weldseam/seam", stamp=msg.stamp, frame_id="robot_base", arrays={"path": self.path},
                                meta={"status": "ok", "calibration": {"valid": True}}))
