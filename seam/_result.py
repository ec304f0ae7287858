"""What the seam pipeline returns (:class:`SeamResult`), in a module of its own.

The organized pipeline (:mod:`weldseam.seam.pipeline`) and the unorganized one
(:mod:`weldseam.seam._scan_view`, whose ``ScanResult`` extends it) both build it; with
the class here neither imports the other's module for it, so the package has no
import cycle (docs/architecture.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class SeamResult:
    """What the pipeline found. Arrays are float64 (n, 3) in the frame's coordinates."""

    status: str
    reason: str = ""
    seam_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    seam_side: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    torch_dir: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    length_m: float = 0.0
    gap_m: float = float("nan")
    joint: str = ""
    confidence: float = 0.0
    """How sure the pipeline is of this seam, in [0, 1] (``_confidence``). A ``no_seam`` result
    refused as unsure keeps the refused candidate's confidence; any other ``no_seam`` has 0."""
    frame_id: str = "camera"
    stamp: int = 0
    seq: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)
    debug: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_json(self) -> dict[str, Any]:
        """The result as CONTRACTS.md section 1 specifies it (plus extra keys)."""
        out: dict[str, Any] = {"status": self.status}
        if self.status != "ok":
            out["reason"] = self.reason
        out["seam_points"] = np.round(self.seam_points, 6).tolist()
        out["path"] = np.round(self.path, 6).tolist()
        out["frame_id"] = self.frame_id
        out["timings_ms"] = {k: round(v, 3) for k, v in self.timings_ms.items()}
        out["torch_dir"] = np.round(self.torch_dir, 5).tolist()
        out["seam_side"] = self.seam_side.astype(int).tolist()
        out["length_m"] = round(self.length_m, 6)
        out["gap_m"] = None if not np.isfinite(self.gap_m) else round(self.gap_m, 6)
        out["joint"] = self.joint
        out["confidence"] = round(float(self.confidence), 4)
        out["stamp"] = int(self.stamp)
        out["seq"] = int(self.seq)
        return out
