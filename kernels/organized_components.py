"""Connected components of a masked organized cloud (PCL's
``OrganizedConnectedComponentSegmentation`` with a Euclidean comparator).

Pixels where ``mask`` is true and the point is finite are nodes; 4- or
8-connected neighbours ``p``, ``q`` are joined when

    |p - q| < max(distance_threshold, depth_factor * (z_p + z_q) / 2),

so the threshold can be absolute (metres) or grow with depth like the sensor's
noise. Components come from a union-find on the pixel grid. Labels are ranked by
size (0 = largest; ties: the component with the lowest pixel index first);
-1 outside the mask and for components outside ``[min_size, max_size]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ThreadEngines
from weldseam.kernels.device import resolve_device

__all__ = ["OrganizedComponentParams", "OrganizedComponentResult", "OrganizedConnectedComponents",
           "organized_components"]


@dataclass(frozen=True)
class OrganizedComponentParams:
    """Parameters of :class:`OrganizedConnectedComponents`.

    distance_threshold: absolute join distance in metres (PCL ``setDistanceThreshold``), default 0.01.
    depth_factor: relative join distance, metres per metre of depth, default 0 (off).
    connectivity: 4 or 8 neighbours, default 8.
    min_size, max_size: kept component sizes in pixels, default 1 and unlimited.
    """

    distance_threshold: float = 0.01
    depth_factor: float = 0.0
    connectivity: int = 8
    min_size: int = 1
    max_size: float = math.inf

    def __post_init__(self) -> None:
        if not (self.distance_threshold >= 0 and self.depth_factor >= 0):
            raise InputError("organized components: thresholds must be >= 0, got "
                             f"{self.distance_threshold}, {self.depth_factor}")
        if self.distance_threshold == 0 and self.depth_factor == 0:
            raise InputError("organized components: distance_threshold or depth_factor must be positive")
        if self.connectivity not in (4, 8):
            raise InputError(f"organized components: connectivity must be 4 or 8, got {self.connectivity}")
        if self.min_size < 1 or self.max_size < self.min_size:
            raise InputError(f"organized components: need 1 <= min_size <= max_size, got {self.min_size}, "
                             f"{self.max_size}")


@dataclass(frozen=True)
class OrganizedComponentResult:
    """labels (H, W) int32 (0 = largest, -1 = none); sizes (K,) int32 descending."""

    labels: np.ndarray
    sizes: np.ndarray

    @property
    def n_components(self) -> int:
        return len(self.sizes)


_ENGINES = ThreadEngines()  # per device and thread


def _engine(device: str, parallel: bool | None = None) -> Any:
    from weldseam.kernels._organized_kernels import _Engine

    return _Engine(device, parallel)




class OrganizedConnectedComponents:
    """``OrganizedConnectedComponents(params, device)(points (H,W,3), mask (H,W) bool)``."""

    def __init__(self, params: OrganizedComponentParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or OrganizedComponentParams()
        self.device = resolve_device(device)
        self._engine = _engine(self.device, _parallel)

    def __call__(self, points: Any, mask: Any = None) -> OrganizedComponentResult:
        return OrganizedComponentResult(*self._engine.run(points, mask, self.params))


def organized_components(points: Any, mask: Any = None, params: OrganizedComponentParams | None = None,
                         device: str | None = None) -> OrganizedComponentResult:
    """One-shot :class:`OrganizedConnectedComponents` (buffers shared per device and thread)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _engine(dev)
    return OrganizedComponentResult(*eng.run(points, mask, params or OrganizedComponentParams()))
