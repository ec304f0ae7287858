"""Height above a support plane, classified in sensor-noise sigmas: one pass over the image.

For a plane ``n . p + d = 0`` (``|n| = 1``) and a depth noise ``sigma(z) = k z^2``,
every valid pixel gets its height ``h = n . p + d`` and three flags:

- ``TABLE``: ``|h| <= max(table_sigma * sigma, table_floor)``: on the plane;
- ``GROW``: ``h > max(grow_sigma * sigma, min_height)``: may belong to an object;
- ``SEED``: ``h > max(seed_sigma * sigma, 2 min_height)``: surely an object (the
  hysteresis seed from which objects grow over ``GROW`` pixels);

and, given a convex outline (the table's visible hull in plane coordinates
``e1``, ``e2``, counter-clockwise), ``OVER``: the pixel's foot on the plane lies
inside the outline (each edge's cross product ``(b - a) x (q - a)`` at least
``-hull_slack``) and ``h <= max_height``. Invalid pixels
get height NaN and no flag. This replaces a dozen full-image NumPy passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, as_organized, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite3
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

TABLE = 1
GROW = 2
SEED = 4
OVER = 8

__all__ = ["GROW", "OVER", "PlaneHeight", "PlaneHeightParams", "SEED", "TABLE"]


@dataclass(frozen=True)
class PlaneHeightParams:
    """Thresholds of :class:`PlaneHeight` (sigmas are multiples of ``sigma(z) = k z^2``).

    seed_sigma, grow_sigma: object seed and grow thresholds, default 3.5 and 1.5.
    min_height: floor of the grow threshold (m), default 0.002 (twice that for seeds).
    table_sigma, table_floor: the on-plane band, default 3 sigma and 0.002 m.
    max_height: tallest object over the outline (m), default 0.6.
    hull_slack: how far outside the outline a foot may lie, as an edge's cross product
        (m^2: edge length times distance), default 0.01 (1 cm beyond a 1 m edge).
    """

    seed_sigma: float = 3.5
    grow_sigma: float = 1.5
    min_height: float = 0.002
    table_sigma: float = 3.0
    table_floor: float = 0.002
    max_height: float = 0.6
    hull_slack: float = 0.01
    # (Rows and a range check shaped like local_fit's parameters: other names, units and
    # limits; nothing to share but the dataclass format.)

    def __post_init__(self) -> None:
        for name in ("seed_sigma", "grow_sigma", "min_height", "table_sigma", "table_floor", "max_height",
                     "hull_slack"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"plane height: {name} must be a non-negative number, got {v}")


@wp.kernel(enable_backward=False)
def _classify(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), plane: wp.vec4, k: float,
              seed_sigma: float, grow_sigma: float, min_height: float, table_sigma: float, table_floor: float,
              height: wp.array(dtype=float), flags: wp.array(dtype=wp.uint8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        p = points[i]
        f = wp.uint8(0)
        h = float(wp.nan)
        if valid[i] != wp.uint8(0) and finite3(p):
            h = plane[0] * p[0] + plane[1] * p[1] + plane[2] * p[2] + plane[3]
            sig = k * p[2] * p[2]
            if wp.abs(h) <= wp.max(table_sigma * sig, table_floor):
                f = f | wp.uint8(1)
            if h > wp.max(grow_sigma * sig, min_height):
                f = f | wp.uint8(2)
            if h > wp.max(seed_sigma * sig, 2.0 * min_height):
                f = f | wp.uint8(4)
        height[i] = h
        flags[i] = f
        i += 1


@wp.kernel(enable_backward=False)
def _over_outline(points: wp.array(dtype=wp.vec3), height: wp.array(dtype=float), e1: wp.vec3, e2: wp.vec3,
                  hull: wp.array(dtype=wp.vec2), n_hull: int, slack: float, max_height: float,
                  flags: wp.array(dtype=wp.uint8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        f = flags[i]
        if (f & wp.uint8(2)) != wp.uint8(0) and height[i] <= max_height:
            p = points[i]
            qx = wp.dot(p, e1)
            qy = wp.dot(p, e2)
            inside = bool(True)
            j = int(0)
            while j < n_hull and inside:
                a = hull[j]
                b = hull[(j + 1) % n_hull]
                # Left of (or on) every edge of a counter-clockwise hull, up to the slack.
                if (b[0] - a[0]) * (qy - a[1]) - (b[1] - a[1]) * (qx - a[0]) < -slack:
                    inside = False
                j += 1
            if inside:
                flags[i] = f | wp.uint8(8)
        i += 1


class PlaneHeight(ChunkedEngine):
    """``PlaneHeight(params, device)``: ``classify(points, valid, plane, k) -> (height, flags)``
    and ``over(hull, e1, e2) -> flags`` on the same image (flat ``(H*W,)`` results)."""

    def __init__(self, params: PlaneHeightParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)
        self.params = params or PlaneHeightParams()
        self._n = 0

    def classify(self, points: Any, valid: Any, plane: np.ndarray, noise_k: float) -> tuple[np.ndarray, np.ndarray]:
        """Height (H, W) float32 (NaN invalid) and flags (H, W) uint8 of ``points (H, W, 3)``."""
        pts = as_organized(points)
        h, w = pts.shape[:2]
        m = np.ascontiguousarray(np.asarray(valid, dtype=np.uint8))
        if m.shape != (h, w):
            raise InputError(f"plane height: mask {m.shape} does not match points {(h, w)}")
        c, prm, n = self.cache, self.params, h * w
        self._points = to_device(c, "points", pts.reshape(-1, 3), wp.vec3)
        v_d = to_device(c, "valid", m.reshape(-1), wp.uint8)
        self._height = c.get("height", n, wp.float32)
        self._flags = c.get("flags", n, wp.uint8)
        self._n, self._shape = n, (h, w)
        self._launch(_classify, n, [self._points, v_d, wp.vec4(*[float(x) for x in plane]), float(noise_k),
                                    float(prm.seed_sigma), float(prm.grow_sigma), float(prm.min_height),
                                    float(prm.table_sigma), float(prm.table_floor), self._height, self._flags])
        return to_host(self._height, n).reshape(h, w), to_host(self._flags, n).reshape(h, w)

    def over(self, hull: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
        """Flags of the last :meth:`classify` with ``OVER`` set on ``GROW`` pixels above the
        outline ``hull (m, 2)`` (counter-clockwise, in plane coordinates along ``e1``, ``e2``)."""
        if self._n == 0:
            raise InputError("plane height: classify an image before testing it against an outline")
        hull = np.ascontiguousarray(np.asarray(hull, dtype=np.float32).reshape(-1, 2))
        h_d = to_device(self.cache, "hull", hull, wp.vec2)
        prm = self.params
        self._launch(_over_outline, self._n, [self._points, self._height, wp.vec3(*map(float, e1)),
                                              wp.vec3(*map(float, e2)), h_d, len(hull), float(prm.hull_slack),
                                              float(prm.max_height), self._flags])
        return to_host(self._flags, self._n).reshape(self._shape)
