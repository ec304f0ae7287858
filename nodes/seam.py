"""seam: the seam pipeline as a graph node. Frames in, seam results out.

Graph file::

    [[node]]
    name = "seam"
    node = "seam"
    params = { device = "cpu", params = "cell/seam.toml", track_table = true }   # all optional

``track_table`` (default true): the table plane of the last frame stands in for the
RANSAC search while it still holds most of its pixels (a fixed camera); a camera that
moves (on the arm) falls back to the search by itself when the plane no longer fits.

Input ``frame`` (latest: a slow pipeline skips stale frames): a frame message
(:func:`weldseam.graph.message.frame_to_message`: ``points`` H x W x 3 or N x 3,
or ``depth`` with ``intrinsics`` in the header). Output ``seam`` (reliable): arrays
``path`` (K,3), ``torch_dir`` (K,3), ``seam_points`` (M,3) in the frame's
coordinates; header ``status`` ("ok" / "no_seam"), ``reason``, ``length_m``,
``gap_m``, ``joint``, ``timings_ms``; the frame's stamp, so latency is measured
from capture. A ``no_seam`` result is sent too (empty arrays): downstream nodes
must know that the seam is gone, not guess it from silence.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO
from weldseam.graph.message import MessageError, message_to_frame

SEAM_ENCODING = "weldseam/seam"


def result_to_message(result) -> Message:
    """A :class:`weldseam.seam.SeamResult` as a graph message."""
    return Message(
        SEAM_ENCODING, stamp=result.stamp, seq=result.seq, frame_id=result.frame_id,
        arrays={"path": np.asarray(result.path, dtype=np.float64).reshape(-1, 3),
                "torch_dir": np.asarray(result.torch_dir, dtype=np.float64).reshape(-1, 3),
                "seam_points": np.asarray(result.seam_points, dtype=np.float64).reshape(-1, 3)},
        meta={"status": result.status, "reason": result.reason, "length_m": result.length_m,
              "gap_m": None if not np.isfinite(result.gap_m) else result.gap_m, "joint": result.joint,
              "confidence": float(result.confidence),
              "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()}})


class SeamNode(Node):
    """Run :class:`weldseam.seam.SeamExtractor` on every frame it gets."""

    inputs = {"frame": "latest"}
    outputs = {"seam": "reliable"}

    @classmethod
    def check_params(cls, params):
        from weldseam.param_ranges import load_checked_seam_params

        device = params.get("device", "cpu")
        if not isinstance(device, str) or not (device == "cpu" or device.startswith("cuda")):
            raise FatalNodeError(f"seam: device {device!r} must be cpu or cuda[:N]")
        load_checked_seam_params(params.get("params"))
        if not isinstance(params.get("track_table", True), bool):
            raise FatalNodeError(f"seam: track_table {params.get('track_table')!r} must be true or false")

    def __init__(self, device: str = "cpu", params: str | None = None, track_table: bool = True, **kw: Any):
        super().__init__(device=device, params=params, track_table=track_table, **kw)
        from weldseam.errors import InputError
        from weldseam.param_ranges import load_checked_seam_params
        from weldseam.seam import SeamExtractor

        try:
            self.extractor = SeamExtractor(load_checked_seam_params(params), device=device, track_table=track_table)
        except InputError as exc:
            raise FatalNodeError(f"seam: {exc}") from None

    def on_input(self, port: str, msg: Message, io: NodeIO) -> None:
        try:
            frame = message_to_frame(msg)
        except (MessageError, KeyError, ValueError) as exc:
            io.log(f"seam: dropping a frame that is not a cloud ({exc})")
            return
        result = self.extractor(frame)
        io.send("seam", result_to_message(result))
        io.report(last_status=result.status, last_ms=round(result.timings_ms.get("total", 0.0), 1))
