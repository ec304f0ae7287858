"""Concave creases of an organized cloud: where the surface folds inwards across a crease pixel.

For a candidate pixel ``p`` (a high-curvature edge, say) and each of the four image directions
``d`` (right, down, down-right, down-left), take the points ``p-``, ``p+`` and the unit normals
``n-``, ``n+`` ``step`` pixels either side of it along ``d``. Where both ends are in the mask,
their normals are finite and they are closer than ``reach_px`` pixel footprints in 3-D
(``|p+ - p-| < reach_px * 2 step * z / focal``: the two ends lie on one surface, not across a
depth jump), the normals turn by ``|n+ - n-|`` and converge by
``c = (n+ - n-) . (p+ - p-) / (|p+ - p-| |n+ - n-|)``. The direction of the largest turn
(the first of equal ones) decides: the pixel is a concave crease when that turn exceeds
``min_turn`` and ``c < max_convergence`` (the normals converge: a fold inwards, a T joint's
inside corner; a half's own rims and corners fold outwards).

The seam's parts stage (``seam._parts``) cuts touching parts apart along these pixels.
One thread per pixel; float32 arithmetic in the order the NumPy formulation evaluates it, so
the CPU result equals that formulation's to the bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_organized, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite3, forward_step
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["ConcaveCreases", "concave_creases"]

MIN_TURN = 0.35         # |n+ - n-| of a crease: about 20 degrees
MAX_CONVERGENCE = -0.3  # the normals converge at least this much
REACH_PX = 4.0          # pixel footprints per pixel of separation the two ends may lie apart


@wp.func
def _norm(v: wp.vec3) -> float:
    # Component by component, left to right (no fused multiply-add): NumPy's float32 norm.
    xx = v[0] * v[0]
    yy = v[1] * v[1]
    zz = v[2] * v[2]
    return wp.sqrt(xx + yy + zz)


@wp.kernel(enable_backward=False)
def _concave(points: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3),
             candidates: wp.array(dtype=wp.uint8), mask: wp.array(dtype=wp.uint8), width: int, height: int,
             step: int, reach: float, focal: float, min_turn: wp.float64, max_convergence: wp.float64,
             out: wp.array(dtype=wp.uint8), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        hit = wp.uint8(0)
        if candidates[i] != wp.uint8(0) and mask[i] != wp.uint8(0):
            x = i % width
            y = i / width
            limit = reach * points[i][2] / focal
            best_turn = float(0.0)
            best_conv = float(0.0)
            for k in range(4):
                dy, dx = forward_step(k)  # right, down, down-right, down-left
                x0 = x - step * dx
                y0 = y - step * dy
                x1 = x + step * dx
                y1 = y + step * dy
                turn = float(0.0)
                conv = float(0.0)
                if x0 >= 0 and x0 < width and y0 >= 0 and y0 < height and x1 >= 0 and x1 < width \
                        and y1 >= 0 and y1 < height:
                    i0 = y0 * width + x0
                    i1 = y1 * width + x1
                    if mask[i0] != wp.uint8(0) and mask[i1] != wp.uint8(0):
                        dp = points[i1] - points[i0]
                        dn = normals[i1] - normals[i0]
                        span = _norm(dp)
                        if finite3(dn) and span < limit:
                            turn = _norm(dn)
                            s = dn[0] * dp[0]
                            s = s + dn[1] * dp[1]
                            s = s + dn[2] * dp[2]
                            conv = s / wp.max(span * turn, float(1.0e-12))
                if turn > best_turn:
                    best_turn = turn
                    best_conv = conv
            if wp.float64(best_turn) > min_turn and wp.float64(best_conv) < max_convergence:
                hit = wp.uint8(1)
        out[i] = hit
        i += 1


class ConcaveCreases(ChunkedEngine):
    """``ConcaveCreases(device)(points (H, W, 3), normals (H, W, 3), candidates (H, W), mask (H, W),
    focal, step=2) -> (H, W) bool``: the candidates across which the surface folds inwards."""

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)

    def __call__(self, points: Any, normals: Any, candidates: Any, mask: Any, focal: float, step: int = 2,
                 min_turn: float = MIN_TURN, max_convergence: float = MAX_CONVERGENCE,
                 reach_px: float = REACH_PX) -> np.ndarray:
        pts = as_organized(points)
        h, w = pts.shape[:2]
        nrm = np.ascontiguousarray(np.asarray(normals, dtype=np.float32))
        cand = np.ascontiguousarray(np.asarray(candidates, dtype=bool))
        m = np.ascontiguousarray(np.asarray(mask, dtype=bool))
        if nrm.shape != (h, w, 3) or cand.shape != (h, w) or m.shape != (h, w):
            raise InputError(f"concave creases: normals {nrm.shape}, candidates {cand.shape} and mask {m.shape} "
                             f"must match points {(h, w)}")
        if not (np.isfinite(focal) and focal > 0) or int(step) < 1:
            raise InputError(f"concave creases: need focal > 0 and step >= 1, got {focal}, {step}")
        n = h * w
        c = self.cache
        out = c.get("out", n, wp.uint8)
        self._launch(_concave, n, [to_device(c, "points", pts.reshape(-1, 3), wp.vec3),
                                   to_device(c, "normals", nrm.reshape(-1, 3), wp.vec3),
                                   to_device(c, "candidates", cand.reshape(-1).view(np.uint8), wp.uint8),
                                   to_device(c, "mask", m.reshape(-1).view(np.uint8), wp.uint8),
                                   w, h, int(step), float(reach_px * 2 * int(step)), float(focal),
                                   float(min_turn), float(max_convergence), out])
        return to_host(out, n).reshape(h, w).astype(bool)


_ENGINES = ThreadEngines()  # per device and thread


def concave_creases(points: Any, normals: Any, candidates: Any, mask: Any, focal: float, step: int = 2,
                    device: str | None = "cpu") -> np.ndarray:
    """(H, W) bool: the ``candidates`` of ``mask`` where the surface folds inwards (module docstring)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = ConcaveCreases(dev)
    return eng(points, normals, candidates, mask, focal, step)
