"""Depth discontinuities of an organized cloud: flying pixels and depth jumps.

Two per-pixel stencils over the 8-neighbourhood, one thread per pixel (CUDA) or
one loop (CPU: a chunked 1-D launch runs about twice as fast there as a 2-D one). ``fp(z) = z / f`` is the pixel footprint at depth ``z``.

**Flying pixels.** Mixed returns at a depth edge sit between the foreground and
the background along the ray, far from every image neighbour. A pixel is kept
when at least ``min_neighbors`` of its 8 neighbours lie within
``footprint_factor * fp(z)`` in 3-D (a surface at a grazing angle still has
neighbours along it).

**Depth jumps.** For neighbours ``p``, ``q = p + d`` (directions right, down and
both diagonals) the step ``D = |q - p|`` is a discontinuity when it exceeds
``jump_factor`` times both the step before ``p`` and the one after ``q`` along
``d`` (a steep but smooth surface has long steps everywhere, a jump has one) and
``jump_factor * fp``; where the steps around are unknown (holes) ``D >
2 jump_factor fp`` decides. Both ``p`` and ``q`` are marked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_organized, to_device, to_host
from weldseam.kernels._funcs import chunk_span, forward_step, unmasked
from weldseam.kernels.device import resolve_device, warp

wp = warp()


@dataclass(frozen=True)
class DepthDiscontinuityParams:
    """focal: focal length in pixels (mean of fx, fy), required.
    footprint_factor: neighbour distance of a surface pixel, in footprints, default 4.
    min_neighbors: close neighbours a surface pixel needs, default 3 (a row of mixed
        pixels along an edge has only its two row neighbours).
    jump_factor: how much longer than its neighbours a step is to be a jump, default 2.5."""

    focal: float
    footprint_factor: float = 4.0
    min_neighbors: int = 3
    jump_factor: float = 2.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.focal) and self.focal > 0):
            raise InputError(f"depth discontinuities: focal length must be positive, got {self.focal}")


@wp.func
def _ok(p: wp.vec3) -> bool:
    return wp.abs(p[0]) <= 3.0e38 and wp.abs(p[1]) <= 3.0e38 and wp.abs(p[2]) <= 3.0e38


@wp.func
def _valid_at(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), y: int, x: int, h: int,
              w: int) -> bool:
    if y < 0 or y >= h or x < 0 or x >= w:
        return False
    j = y * w + x
    return valid[j] != wp.uint8(0) and _ok(points[j])


@wp.kernel(enable_backward=False)
def _surface(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), w: int, h: int, factor: float,
             min_neighbors: int, out: wp.array(dtype=wp.uint8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        y = i / w
        x = i - y * w
        p = points[i]
        keep = wp.uint8(0)
        if valid[i] != wp.uint8(0) and _ok(p):
            tau = factor * p[2]
            tau2 = tau * tau
            count = int(0)
            # Most pixels lie on a surface and meet min_neighbors within the first few
            # neighbours: counting stops there.
            # A neighbour's own finiteness needs no test: a non-finite one is never nearer than tau.
            for k in range(9):
                dy = k / 3 - 1
                dx = k % 3 - 1
                if count < min_neighbors and (dy != 0 or dx != 0):
                    yy = y + dy
                    xx = x + dx
                    if yy >= 0 and yy < h and xx >= 0 and xx < w:
                        j = i + dy * w + dx
                        if valid[j] != wp.uint8(0) and wp.length_sq(points[j] - p) < tau2:
                            count += 1
            if count >= min_neighbors:
                keep = wp.uint8(1)
        out[i] = keep
        i += 1


@wp.kernel(enable_backward=False)
def _jumps(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), where: wp.array(dtype=wp.uint8),
           use_where: int, w: int, h: int, inv_focal: float, factor: float, out: wp.array(dtype=wp.uint8), n: int,
           chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        y = i / w
        x = i - y * w
        if _valid_at(points, valid, y, x, h, w) and unmasked(where, use_where, i):
            p = points[i]
            fp = p[2] * inv_focal
            for k in range(4):
                dy, dx = forward_step(k)  # right, down, down-right, down-left
                if _valid_at(points, valid, y + dy, x + dx, h, w):
                    j = i + dy * w + dx
                    q = points[j]
                    step = wp.length(q - p)
                    # The steps just before p and just after q along the same direction;
                    # -1 where unknown (a hole or the border).
                    before = float(-1.0)
                    if _valid_at(points, valid, y - dy, x - dx, h, w):
                        before = wp.length(p - points[i - dy * w - dx])
                    after = float(-1.0)
                    if _valid_at(points, valid, y + 2 * dy, x + 2 * dx, h, w):
                        after = wp.length(points[j + dy * w + dx] - q)
                    around = wp.max(before, after)
                    jump = False
                    if around >= 0.0:
                        jump = step > factor * around and step > factor * fp
                    else:
                        jump = step > 2.0 * factor * fp
                    if jump:
                        out[i] = wp.uint8(1)
                        out[j] = wp.uint8(1)  # benign race: every writer stores 1
        i += 1


class DepthDiscontinuities(ChunkedEngine):
    """``DepthDiscontinuities(params, device)``: ``.surface(points, valid)`` and ``.jumps(points, valid)``.

    ``points`` (H, W, 3) float32, ``valid`` (H, W) bool; both return (H, W) bool.
    """

    def __init__(self, params: DepthDiscontinuityParams, device: str | None = None, *,
                 _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)
        self.params = params

    def _inputs(self, points: Any, valid: Any):
        pts = as_organized(points)
        h, w = pts.shape[:2]
        m = np.ascontiguousarray(np.asarray(valid, dtype=np.uint8))
        if m.shape != (h, w):
            raise InputError(f"depth discontinuities: mask {m.shape} does not match points {(h, w)}")
        return (to_device(self.cache, "points", pts.reshape(-1, 3), wp.vec3),
                to_device(self.cache, "valid", m.reshape(-1), wp.uint8), h, w)

    def surface(self, points: Any, valid: Any) -> np.ndarray:
        """Valid pixels that are not flying pixels."""
        p_d, v_d, h, w = self._inputs(points, valid)
        out = self.cache.get("out", h * w, wp.uint8)
        prm = self.params
        self._launch(_surface, h * w, [p_d, v_d, w, h, float(prm.footprint_factor / prm.focal),
                                       int(prm.min_neighbors), out], gpu_chunk=1)
        return to_host(out).astype(bool).reshape(h, w)

    def jumps(self, points: Any, valid: Any, where: Any = None) -> np.ndarray:
        """Pixels on either side of a depth jump.

        ``where`` (H, W) bool, optional: only steps that start at these pixels are
        tested (for a mask of wanted pixels: that mask dilated by one, since a jump
        marks both of its pixels).
        """
        p_d, v_d, h, w = self._inputs(points, valid)
        if where is None:
            w_d = v_d
        else:
            wm = np.ascontiguousarray(np.asarray(where, dtype=np.uint8))
            if wm.shape != (h, w):
                raise InputError(f"depth discontinuities: mask {wm.shape} does not match points {(h, w)}")
            w_d = to_device(self.cache, "where", wm.reshape(-1), wp.uint8)
        out = self.cache.zeros("out", h * w, wp.uint8)
        prm = self.params
        self._launch(_jumps, h * w, [p_d, v_d, w_d, int(where is not None), w, h, float(1.0 / prm.focal),
                                     float(prm.jump_factor), out], gpu_chunk=1)
        return to_host(out).astype(bool).reshape(h, w)


_ENGINES = ThreadEngines()  # per device and thread


def depth_discontinuities(params: DepthDiscontinuityParams, device: str | None = None) -> DepthDiscontinuities:
    """The shared :class:`DepthDiscontinuities` of ``device`` (and of the calling thread), set to ``params``.

    One engine per device, not per parameter set: the focal length changes with every
    virtual camera of a scan, and an engine per value would keep a frame's buffers
    alive for each of them.
    """
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = DepthDiscontinuities(params, dev)
    eng.params = params
    return eng
