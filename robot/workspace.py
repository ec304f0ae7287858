"""The workspace box and tip speed limit that every layer able to move the arm enforces.

The same box is checked by the tracker (whole plans, before the first move), the
controller drivers (each target, before it is sent), the simulated controller and
``weldseam.bas`` on the controller (each command block, refused with an ACK code).
A box is convex, so a straight move between two points inside it stays inside;
checking the end point of every move is enough (blending only cuts corners, which
stays within the convex hull of the targets).

Each layer holds its own copy of the limits: a controller takes them from its own
configuration (the BASIC program's constants, the simulator's options), never from
the PC, so a client that writes registers cannot widen them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_WORKSPACE", "Workspace"]


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box for the tool tip (robot base frame, m) and the fastest tip speed (m/s)."""

    lo: tuple[float, float, float] = (0.15, -0.45, -0.10)
    hi: tuple[float, float, float] = (0.80, 0.45, 0.50)
    max_speed: float = 0.5

    def __post_init__(self):
        lo = np.asarray(self.lo, dtype=np.float64)
        hi = np.asarray(self.hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("workspace lo and hi must be three finite numbers each")
        if np.any(lo >= hi):
            raise ValueError("workspace lo must be below hi on every axis")
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            raise ValueError(f"workspace max_speed must be > 0 m/s, got {self.max_speed!r}")
        object.__setattr__(self, "lo", tuple(float(v) for v in lo))
        object.__setattr__(self, "hi", tuple(float(v) for v in hi))

    def outside(self, position) -> str | None:
        """Why ``position`` (3,) m is not an allowed target, or None when it is."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            return f"target {p.tolist()} is not finite"
        if np.any(p < self.lo) or np.any(p > self.hi):
            return (f"target {np.round(p, 4).tolist()} m is outside the workspace box "
                    f"{list(self.lo)}..{list(self.hi)}")
        return None

    def too_fast(self, speed: float) -> str | None:
        """Why ``speed`` (m/s) is not an allowed tip speed, or None when it is."""
        if not (math.isfinite(speed) and speed > 0):
            return f"speed must be > 0 m/s, got {speed}"
        if speed > self.max_speed * (1 + 1e-9):
            return f"speed {speed * 1000:.0f} mm/s exceeds the limit {self.max_speed * 1000:.0f} mm/s"
        return None


DEFAULT_WORKSPACE = Workspace()
