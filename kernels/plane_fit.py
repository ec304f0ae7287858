"""Least-squares refit of a plane to the pixels in a band around it, and the band's noise scale.

The support plane (table) is found by RANSAC on a subsample, then refit to the
pixels near it and its depth noise measured there. Both are reductions over a
strided grid of an organized cloud ``points (H, W, 3)``: pixel ``(s i, s j)`` of
stride ``s``, valid, with height ``h = n . p + d`` inside the band

    |h| < band(z),   band(z) = band                          (fixed, metres), or
                     band(z) = max(band_k * z^2, band_min)   (noise-scaled).

**Refit** (:meth:`PlaneFit.refit`): one pass accumulates, in float64, the count,
``sum q`` and ``sum q q^T`` of ``q = p - p0`` with ``p0 = -d n`` (the foot of the
origin on the plane: moments about a nearby point are well conditioned). The
host takes the covariance ``C = sum q q^T - (sum q)(sum q)^T / count`` and its
smallest eigenvector ``n'``; the plane through the band's centroid ``c``:
``(n', -n' . c)``, oriented with ``d >= 0`` (the sensor origin on its positive side).

**Noise** (:meth:`PlaneFit.noise_scale`): the median over the band of
``r = |h| / z^2`` (depth noise grows as ``sigma = k z^2`` for stereo and ToF
sensors; ``k ~ 1.4826 median r`` for Gaussian noise). Found without sorting by a
two-level histogram: ``NBINS`` bins over ``[0, R_MAX)`` (values beyond go to the
last bin), then ``NBINS`` bins inside the bin that holds the median's rank; the
answer is that fine bin's centre, within ``R_MAX / NBINS^2`` (5e-8 1/m) of the
exact median.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, as_organized, to_device
from weldseam.kernels._funcs import chunk_span, finite3
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["PlaneFit"]

NBINS = 4096
R_MAX = 0.8  # 1/m: |h| / z^2 of an 8 mm band at 0.1 m; every real table pixel is below it


@wp.func
def _band_height(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), w: int, stride: int,
                 cols: int, e: int, plane: wp.vec4d, band: float, band_k: float, band_min: float) -> wp.vec4d:
    # (h, x, y, z) of strided pixel e when it is valid and inside the band, else h = NaN.
    y = (e / cols) * stride
    x = (e % cols) * stride
    i = y * w + x
    out = wp.vec4d(wp.float64(wp.nan), 0.0, 0.0, 0.0)
    if valid[i] != wp.uint8(0):
        p = points[i]
        if finite3(p):
            pd = wp.vec3d(p)
            h = plane[0] * pd[0] + plane[1] * pd[1] + plane[2] * pd[2] + plane[3]
            lim = wp.float64(band)
            if band_k > 0.0:
                lim = wp.float64(wp.max(band_k * p[2] * p[2], band_min))
            if wp.abs(h) < lim:
                out = wp.vec4d(h, pd[0], pd[1], pd[2])
    return out


@wp.kernel(enable_backward=False)
def _band_moments(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), w: int, stride: int,
                  cols: int, plane: wp.vec4d, band: float, band_k: float, band_min: float, p0: wp.vec3d,
                  sums: wp.array(dtype=wp.float64), n: int, chunk: int):
    # Per-thread partial sums, then one atomic add per moment (few atomics on a GPU).
    e, end = chunk_span(wp.tid(), chunk, n)
    cnt = wp.float64(0.0)
    s = wp.vec3d()
    m = wp.mat33d()
    while e < end:
        v = _band_height(points, valid, w, stride, cols, e, plane, band, band_k, band_min)
        if not wp.isnan(v[0]):
            q = wp.vec3d(v[1], v[2], v[3]) - p0
            cnt += wp.float64(1.0)
            s += q
            m += wp.outer(q, q)
        e += 1
    if cnt > wp.float64(0.0):
        wp.atomic_add(sums, 0, cnt)
        for k in range(3):
            wp.atomic_add(sums, 1 + k, s[k])
        wp.atomic_add(sums, 4, m[0, 0])
        wp.atomic_add(sums, 5, m[0, 1])
        wp.atomic_add(sums, 6, m[0, 2])
        wp.atomic_add(sums, 7, m[1, 1])
        wp.atomic_add(sums, 8, m[1, 2])
        wp.atomic_add(sums, 9, m[2, 2])


@wp.kernel(enable_backward=False)
def _band_histogram(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), w: int, stride: int,
                    cols: int, plane: wp.vec4d, band: float, lo: wp.float64, width: wp.float64,
                    bins: wp.array(dtype=wp.int32), below: wp.array(dtype=wp.int32), n: int, chunk: int):
    # r = |h| / z^2 of the band's pixels into NBINS bins of ``width`` from ``lo``
    # (clamped at the top); ``below`` counts those under ``lo``.
    e, end = chunk_span(wp.tid(), chunk, n)
    while e < end:
        v = _band_height(points, valid, w, stride, cols, e, plane, band, 0.0, 0.0)
        if not wp.isnan(v[0]):
            r = wp.abs(v[0]) / (v[3] * v[3])
            if r < lo:
                wp.atomic_add(below, 0, 1)
            else:
                b = wp.min(int((r - lo) / width), NBINS - 1)
                wp.atomic_add(bins, b, 1)
        e += 1


class PlaneFit(ChunkedEngine):
    """``PlaneFit(device)``: :meth:`refit` and :meth:`noise_scale` of a plane on an organized
    cloud (see the module docstring). Buffers are the engine's own, reused every frame."""

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)

    def _prepare(self, points: Any, valid: Any, stride: int) -> tuple[Any, Any, int, int, int]:
        pts = as_organized(points)
        h, w = pts.shape[:2]
        m = np.asarray(valid)
        if m.shape != (h, w):
            raise InputError(f"plane fit: mask {m.shape} does not match points {(h, w)}")
        if int(stride) < 1:
            raise InputError(f"plane fit: stride must be >= 1, got {stride}")
        m = m.view(np.uint8) if m.dtype == np.bool_ and m.flags.c_contiguous else np.ascontiguousarray(m, np.uint8)
        p_d = to_device(self.cache, "points", pts.reshape(-1, 3), wp.vec3)
        v_d = to_device(self.cache, "valid", m.reshape(-1), wp.uint8)
        rows, cols = -(-h // stride), -(-w // stride)
        return p_d, v_d, w, cols, rows * cols

    def refit(self, points: Any, valid: Any, plane: np.ndarray, stride: int = 1, band: float = 0.0,
              band_k: float = 0.0, band_min: float = 0.0) -> tuple[int, np.ndarray]:
        """``(count, plane (4,) float64)``: the least-squares plane of the band's pixels
        (the input ``plane`` back, unchanged, when fewer than 3 are in the band)."""
        p_d, v_d, w, cols, n = self._prepare(points, valid, stride)
        pl = np.asarray(plane, np.float64)
        p0 = -pl[3] * pl[:3]
        sums = self.cache.zeros("sums", 10, wp.float64)
        self._launch(_band_moments, n, [p_d, v_d, w, int(stride), cols, wp.vec4d(*pl.tolist()), float(band),
                                        float(band_k), float(band_min), wp.vec3d(*p0.tolist()), sums], gpu_chunk=64)
        s = sums.numpy()
        count = int(s[0])
        if count < 3:
            return count, pl.copy()
        mean = s[1:4] / s[0]
        mm = np.array([[s[4], s[5], s[6]], [s[5], s[7], s[8]], [s[6], s[8], s[9]]])
        _, vecs = np.linalg.eigh(mm - s[0] * np.outer(mean, mean))
        nrm = vecs[:, 0]
        out = np.array([nrm[0], nrm[1], nrm[2], -nrm @ (mean + p0)])
        return count, (-out if out[3] < 0 else out)

    def noise_scale(self, points: Any, valid: Any, plane: np.ndarray, stride: int, band: float) -> tuple[int, float]:
        """``(count, median of |h| / z^2)`` over the pixels with ``|h| < band`` (NaN when none)."""
        p_d, v_d, w, cols, n = self._prepare(points, valid, stride)
        pl = wp.vec4d(*np.asarray(plane, np.float64).tolist())
        bins = self.cache.get("bins", NBINS, wp.int32)
        below = self.cache.get("below", 1, wp.int32)
        lo, width = 0.0, R_MAX / NBINS
        rank = None
        for _ in range(2):
            bins.zero_()
            below.zero_()
            self._launch(_band_histogram, n, [p_d, v_d, w, int(stride), cols, pl, float(band), wp.float64(lo),
                                              wp.float64(width), bins, below], gpu_chunk=64)
            hist = bins.numpy()
            if rank is None:
                total = int(hist.sum())
                if total == 0:
                    return 0, float("nan")
                rank = (total - 1) // 2  # the lower middle, 0-based
            seen = rank - int(below.numpy()[0])
            b = int(np.searchsorted(np.cumsum(hist), seen, side="right"))
            lo, width = lo + b * width, width / NBINS
        return total, lo + 0.5 * width * NBINS  # the centre of the fine bin [lo, lo + width * NBINS)
