"""Local plane fit of an organized cloud: how far each pixel lies behind its neighbours' plane.

For every pixel ``p`` of a mask, the neighbours ``q`` in the ``(2r+1) x (2r+1)``
window around it that are in the mask, finite and within ``reach`` of ``p`` in
3-D (``reach = reach_factor * r * z_p / focal``: a window never reaches across a
depth discontinuity onto another surface) give a least-squares plane: their
centroid ``c`` and the eigenvector ``n`` of the smallest eigenvalue of their
covariance, turned towards the camera (``n . p < 0``). The pixel's *residual* is

    ``e = n . (c - p)``   (metres)

positive when ``p`` lies behind the plane as the camera sees it. A narrow gap
between two flush parts (its pixels see into the gap), a concave crease (a T or
corner fillet) and the foot of a step (a lap joint) are ridges of positive
residual; convex edges are negative, flat and gently curved surfaces near zero.
Pixels outside the mask, or with fewer than ``min_neighbors`` neighbours, get NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_organized, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite3
from weldseam.kernels.device import resolve_device, warp
from weldseam.kernels.normals import _smallest_eigenvector

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["LocalPlaneFit", "LocalFitParams", "LocalFitResult", "local_plane_residual"]


@dataclass(frozen=True)
class LocalFitParams:
    """radius: window half-width (px), >= 1. focal: focal length (px).
    reach_factor: neighbours farther than ``reach_factor * radius * z / focal`` from the pixel
    in 3-D are on another surface (default 3: a surface may slope 70 degrees away from the camera).
    min_neighbors: fewer neighbours give no fit (default 6).
    stride: every this-many-th row and column of the window is read (1: all; a plane needs a
    few dozen points, not the 225 of a 15 x 15 window)."""

    radius: int = 4
    focal: float = 525.0
    reach_factor: float = 3.0
    min_neighbors: int = 6
    stride: int = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, np.integer)) and 1 <= self.radius <= 32):
            raise InputError(f"local fit: radius must be an integer 1-32 px, got {self.radius}")
        for name in ("focal", "reach_factor"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"local fit: {name} must be a positive number, got {v}")
        if not (isinstance(self.stride, (int, np.integer)) and 1 <= self.stride <= self.radius):
            raise InputError(f"local fit: stride must be an integer 1-radius, got {self.stride}")
        if self.min_neighbors < 3:
            raise InputError(f"local fit: min_neighbors must be >= 3, got {self.min_neighbors}")


@dataclass
class LocalFitResult:
    residual: np.ndarray  # (H, W) float32, m; NaN where no fit
    normal: np.ndarray    # (H, W, 3) float32, unit, towards the camera; NaN where no fit


@wp.kernel(enable_backward=False)
def _fit(points: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.uint8), width: int, height: int, r: int,
         stride: int, reach_scale: float, min_nb: int, residual: wp.array(dtype=float), normal: wp.array(dtype=wp.vec3),
         n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        e = float(wp.nan)
        nv = wp.vec3(wp.nan, wp.nan, wp.nan)
        p = points[i]
        if mask[i] != wp.uint8(0) and finite3(p):
            y = i / width
            x = i - y * width
            reach = reach_scale * p[2]
            reach2 = reach * reach
            cnt = int(0)
            sx = wp.float64(0.0)
            sy = wp.float64(0.0)
            sz = wp.float64(0.0)
            sxx = wp.float64(0.0)
            sxy = wp.float64(0.0)
            sxz = wp.float64(0.0)
            syy = wp.float64(0.0)
            syz = wp.float64(0.0)
            szz = wp.float64(0.0)
            yy = y - r
            y1 = wp.min(height - 1, y + r)
            while yy < 0:
                yy += stride
            while yy <= y1:
                xx = x - r
                x1 = wp.min(width - 1, x + r)
                while xx < 0:
                    xx += stride
                while xx <= x1:
                    j = yy * width + xx
                    q = points[j]
                    if mask[j] != wp.uint8(0) and finite3(q):
                        d = q - p  # relative to the pixel: sums stay small, float64 keeps them exact
                        if wp.dot(d, d) <= reach2:
                            dx = wp.float64(d[0])
                            dy = wp.float64(d[1])
                            dz = wp.float64(d[2])
                            cnt += 1
                            sx += dx
                            sy += dy
                            sz += dz
                            sxx += dx * dx
                            sxy += dx * dy
                            sxz += dx * dz
                            syy += dy * dy
                            syz += dy * dz
                            szz += dz * dz
                    xx += stride
                yy += stride
            if cnt >= min_nb:
                inv = wp.float64(1.0) / wp.float64(cnt)
                mx = sx * inv
                my = sy * inv
                mz = sz * inv
                ev = _smallest_eigenvector(sxx * inv - mx * mx, sxy * inv - mx * my, sxz * inv - mx * mz,
                                           syy * inv - my * my, syz * inv - my * mz, szz * inv - mz * mz)
                nx = float(ev[0])
                ny = float(ev[1])
                nz = float(ev[2])
                if nx * p[0] + ny * p[1] + nz * p[2] > 0.0:
                    nx = -nx
                    ny = -ny
                    nz = -nz
                nv = wp.vec3(nx, ny, nz)
                e = float(wp.float64(nx) * mx + wp.float64(ny) * my + wp.float64(nz) * mz)
        residual[i] = e
        normal[i] = nv
        i += 1


class LocalPlaneFit(ChunkedEngine):
    """``LocalPlaneFit(device)(points (H, W, 3), mask (H, W), params) -> LocalFitResult``."""

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)

    def __call__(self, points: Any, mask: Any, params: LocalFitParams) -> LocalFitResult:
        pts = as_organized(points)
        h, w = pts.shape[:2]
        m = np.ascontiguousarray(np.asarray(mask, dtype=np.uint8))
        if m.shape != (h, w):
            raise InputError(f"local fit: mask {m.shape} does not match points {(h, w)}")
        c, n = self.cache, h * w
        p_d = to_device(c, "points", pts.reshape(-1, 3), wp.vec3)
        m_d = to_device(c, "mask", m.reshape(-1), wp.uint8)
        res = c.get("residual", n, wp.float32)
        nrm = c.get("normal", n, wp.vec3)
        self._launch(_fit, n, [p_d, m_d, w, h, int(params.radius), int(params.stride),
                               float(params.reach_factor * params.radius / params.focal),
                               int(params.min_neighbors), res, nrm], gpu_chunk=1)
        return LocalFitResult(to_host(res, n).reshape(h, w), to_host(nrm, n).reshape(h, w, 3))


_ENGINES = ThreadEngines()  # per device and thread


def local_plane_residual(points: Any, mask: Any, params: LocalFitParams, device: str | None = "cpu") -> LocalFitResult:
    """Residual and normal of each masked pixel's local plane (module docstring); one engine per device and thread."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = LocalPlaneFit(dev)
    return eng(points, mask, params)
