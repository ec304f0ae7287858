"""Synthetic sources: frames and numbered messages at a fixed rate, for demos, tests and benches."""

from __future__ import annotations

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO

#: payload name -> (array name, shape); float32 like the camera's depth and cloud frames
PAYLOADS = {
    "depth": ("depth", (424, 512)),        # 512x424 depth image, 0.87 MB
    "cloud": ("points", (800, 1280, 3)),   # 1280x800 organized xyz cloud, 12.3 MB
    "small": ("depth", (8, 8)),
}


class SyntheticSource(Node):
    """Publishes float32 frames at ``rate_hz`` (0 = flat out) on ``frame``, stamped at creation.

    Parameters: ``payload`` ("depth" | "cloud" | "small", default "depth"), ``rate_hz``
    (default 30), ``count`` (stop after that many frames, default 0 = forever),
    ``seed`` (default 0). The frame's pixels change every frame (a moving ramp plus noise).
    """

    outputs = {"frame": "latest"}

    @classmethod
    def check_params(cls, params):
        cls(**params)

    def __init__(self, payload: str = "depth", rate_hz: float = 30.0, count: int = 0, seed: int = 0):
        super().__init__()
        if payload not in PAYLOADS:
            raise FatalNodeError(f"payload {payload!r} unknown (choose from {', '.join(PAYLOADS)})")
        if not (isinstance(rate_hz, (int, float)) and 0 <= rate_hz <= 10_000):
            raise FatalNodeError(f"rate_hz {rate_hz!r} must be 0..10000 (0 = flat out)")
        if not isinstance(count, int) or count < 0:
            raise FatalNodeError(f"count {count!r} must be a whole number >= 0 (0 = forever)")
        self.array_name, self.shape = PAYLOADS[payload]
        self.rate_hz = float(rate_hz)
        self.count = int(count)
        rng = np.random.default_rng(seed)
        self.base = (1.0 + 0.01 * rng.standard_normal(self.shape)).astype(np.float32)

    def run(self, io: NodeIO) -> None:
        period = 1.0 / self.rate_hz if self.rate_hz > 0 else 0.0
        next_ns = io.now_ns()
        sent = 0
        encoding = "weldseam/depth" if self.array_name == "depth" else "weldseam/cloud"
        # A loaned message: the frame is computed straight into the wire buffer (as a camera
        # driver would copy its image there), so sending needs no encode copy.
        msg = io.loan("frame", encoding, {self.array_name: (np.float32, self.shape)})
        frame = msg.arrays[self.array_name]
        while not io.stopping and (self.count <= 0 or sent < self.count):
            np.add(self.base, np.float32(0.001 * (sent % 100)), out=frame)
            msg.stamp = io.now_ns()
            io.send("frame", msg)
            sent += 1
            if period:
                next_ns += int(period * 1e9)
                delay = (next_ns - io.now_ns()) / 1e9
                if delay < -period:  # fell behind (a stall): re-anchor instead of bursting
                    next_ns = io.now_ns()
                elif delay > 0 and io.wait(delay):
                    break
        while not io.wait(3600):  # a finished source idles until stopped
            pass


class SequenceSource(Node):
    """Publishes ``count`` numbered messages (meta ``value`` = 0, 1, ...) on reliable ``out``.

    Parameters: ``rate_hz`` (default 100, 0 = flat out), ``count`` (default 100, 0 = forever),
    ``start_delay_s`` (default 0: extra wait after a subscriber appeared on ``out``).
    """

    outputs = {"out": "reliable"}

    @classmethod
    def check_params(cls, params):
        cls(**params)

    def __init__(self, rate_hz: float = 100.0, count: int = 100, start_delay_s: float = 0.0):
        super().__init__()
        if not (isinstance(rate_hz, (int, float)) and 0 <= rate_hz <= 10_000):
            raise FatalNodeError(f"rate_hz {rate_hz!r} must be 0..10000 (0 = flat out)")
        if not isinstance(count, int) or count < 0 or not (isinstance(start_delay_s, (int, float))
                                                           and start_delay_s >= 0):
            raise FatalNodeError("count must be a whole number >= 0 and start_delay_s >= 0")
        self.rate_hz, self.count, self.start_delay_s = float(rate_hz), int(count), float(start_delay_s)

    def run(self, io: NodeIO) -> None:
        io.wait_matched("out", timeout_s=30.0)
        if io.wait(self.start_delay_s):
            return
        period = 1.0 / self.rate_hz if self.rate_hz > 0 else 0.0
        value = 0
        while not io.stopping and (self.count <= 0 or value < self.count):
            io.send("out", Message("weldseam/sequence", stamp=io.now_ns(), meta={"value": value}))
            value += 1
            if period and io.wait(period):
                return
        while not io.wait(3600):
            pass
