"""Per-pixel normals of an organized cloud (PCL's ``IntegralImageNormalEstimation``).

For every valid pixel a square window of ``s`` pixels is averaged with integral
images (box sums in O(1) per pixel, float64 accumulators):

* the window edge is ``s = int(min(D, smoothing_size + z/10))`` (or without the
  ``z/10`` term when ``depth_dependent_smoothing`` is off), where ``D`` is the
  chamfer distance (steps 1 and 1.4 px) to the nearest depth jump, so the window
  never crosses a discontinuity. A jump between neighbours ``p``, ``q`` is
  ``|z_p - z_q| > 2 * max_depth_change_factor * (|z_p| + 1)`` (PCL's formula) or
  a NaN. Pixels with ``s <= 2`` get no normal;
* ``covariance``: ``C = sum p p^T - (sum p)(sum p)^T / n`` over the window's finite
  points; the normal is the eigenvector of the smallest eigenvalue ``l0`` and the
  curvature (surface variation) is ``l0 / (l0 + l1 + l2)``;
* ``average_3d_gradient``: the mean horizontal and vertical central differences
  ``g_x``, ``g_y`` over the window; ``n = g_y x g_x / |g_y x g_x|`` (no curvature);
* normals are flipped towards the viewpoint at the origin (``n . p <= 0``).

``border_policy="ignore"`` (PCL's BORDER_POLICY_IGNORE) leaves a border of
``int(smoothing_size)`` pixels without normals. NaN marks every undefined value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_organized, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite1, finite3
from weldseam.kernels._grid import bounding_box
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["NormalParams", "NormalResult", "NormalEstimation", "estimate_normals"]

METHODS = ("covariance", "average_3d_gradient")


@dataclass(frozen=True)
class NormalParams:
    """Parameters of :class:`NormalEstimation` (PCL names).

    method: "covariance" (PCL COVARIANCE_MATRIX) or "average_3d_gradient" (PCL AVERAGE_3D_GRADIENT).
    smoothing_size: window edge in pixels (PCL ``setNormalSmoothingSize``), default 10.0.
    max_depth_change_factor: depth-jump factor, dimensionless (PCL ``setMaxDepthChangeFactor``),
        default 0.02; the jump threshold is ``2 * factor * (|z| + 1)`` metres.
    depth_dependent_smoothing: grow the window by ``z / 10`` px (PCL
        ``setDepthDependentSmoothing``), default True.
    border_policy: "ignore" (PCL BORDER_POLICY_IGNORE), the only one implemented.
    """

    method: str = "covariance"
    smoothing_size: float = 10.0
    max_depth_change_factor: float = 0.02
    depth_dependent_smoothing: bool = True
    border_policy: str = "ignore"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"normals: method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if not (np.isfinite(self.smoothing_size) and self.smoothing_size > 0):
            raise InputError(f"normals: smoothing_size must be a positive number of pixels, got {self.smoothing_size}")
        if not (np.isfinite(self.max_depth_change_factor) and self.max_depth_change_factor > 0):
            raise InputError("normals: max_depth_change_factor must be positive, "
                             f"got {self.max_depth_change_factor}")
        if self.border_policy != "ignore":
            raise InputError(f"normals: border_policy {self.border_policy!r} is not implemented (use 'ignore')")


@dataclass(frozen=True)
class NormalResult:
    """normals (H, W, 3) float32 unit vectors towards the camera, NaN where undefined;
    curvature (H, W) float32 surface variation (covariance method; NaN otherwise)."""

    normals: np.ndarray
    curvature: np.ndarray


# ----------------------------------------------------------------------------- kernels
#
# Integral images hold, per pixel, float64 channels at stride NCH: for the
# covariance method the count, sum(p - o) and the six sums of (p - o)(p - o)^T
# (o = the cloud's centre, to keep the second-order sums well conditioned);
# for average_3d_gradient count_x, sum dx (3), count_y, sum dy (3).

NCH = 10


@wp.func
def _jump(za: float, zb: float, factor: float) -> bool:
    # PCL: |z_a - z_b| > factor * (|z_a| + 1) * 2, and NaN counts as a jump.
    thr = factor * (wp.abs(za) + 1.0) * 2.0
    return not (wp.abs(za - zb) <= thr)


@wp.kernel(enable_backward=False)
def _depth_marks(points: wp.array(dtype=wp.vec3), width: int, height: int, factor: float, cap: int,
                 dist: wp.array(dtype=wp.int32), n: int, chunk: int):
    # A pixel is marked (distance 0) when PCL's depth-change test fails between it
    # and a right/lower neighbour, in either role; PCL tests pixels with x < W-1, y < H-1.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        z = points[i][2]
        m = False
        if x < width - 1 and y < height - 1:
            m = _jump(z, points[i + 1][2], factor) or _jump(z, points[i + width][2], factor)
        if x > 0 and x - 1 < width - 1 and y < height - 1:
            m = m or _jump(points[i - 1][2], z, factor)
        if y > 0 and x < width - 1:
            m = m or _jump(points[i - width][2], z, factor)
        d = cap
        if m:
            d = 0
        dist[i] = d
        i += 1


@wp.kernel(enable_backward=False)
def _chamfer_seq(dist: wp.array(dtype=wp.int32), width: int, height: int):
    # Two-pass chamfer transform with steps 10 and 14 (PCL's 1 and 1.4, in tenths).
    y = int(0)
    while y < height:
        x = int(0)
        while x < width:
            i = y * width + x
            d = dist[i]
            if x > 0:
                d = wp.min(d, dist[i - 1] + 10)
            if y > 0:
                d = wp.min(d, dist[i - width] + 10)
                if x > 0:
                    d = wp.min(d, dist[i - width - 1] + 14)
                if x < width - 1:
                    d = wp.min(d, dist[i - width + 1] + 14)
            dist[i] = d
            x += 1
        y += 1
    y = height - 1
    while y >= 0:
        x = width - 1
        while x >= 0:
            i = y * width + x
            d = dist[i]
            if x < width - 1:
                d = wp.min(d, dist[i + 1] + 10)
            if y < height - 1:
                d = wp.min(d, dist[i + width] + 10)
                if x < width - 1:
                    d = wp.min(d, dist[i + width + 1] + 14)
                if x > 0:
                    d = wp.min(d, dist[i + width - 1] + 14)
            dist[i] = d
            x -= 1
        y -= 1


@wp.kernel(enable_backward=False)
def _chamfer_relax(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32), width: int, height: int,
                   n: int, chunk: int):
    # One Jacobi step of the same transform; k steps make every distance below 10 k exact.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        x = i % width
        y = i / width
        d = src[i]
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                xx = x + dx
                yy = y + dy
                if xx >= 0 and xx < width and yy >= 0 and yy < height and (dx != 0 or dy != 0):
                    step = 10
                    if dx != 0 and dy != 0:
                        step = 14
                    d = wp.min(d, src[yy * width + xx] + step)
        dst[i] = d
        i += 1


@wp.func
def _feature(points: wp.array(dtype=wp.vec3), i: int, x: int, y: int, width: int, height: int, method: int,
             o: wp.vec3d, f: int) -> wp.float64:
    """Channel ``f`` of pixel i's contribution to the integral images."""
    zero = wp.float64(0.0)
    if method == 0:
        p = points[i]
        if not finite3(p):
            return zero
        q = wp.vec3d(p) - o
        if f == 0:
            return wp.float64(1.0)
        if f == 1:
            return q[0]
        if f == 2:
            return q[1]
        if f == 3:
            return q[2]
        if f == 4:
            return q[0] * q[0]
        if f == 5:
            return q[0] * q[1]
        if f == 6:
            return q[0] * q[2]
        if f == 7:
            return q[1] * q[1]
        if f == 8:
            return q[1] * q[2]
        return q[2] * q[2]
    # average_3d_gradient: central differences, zero but counted on the border (PCL's diff images)
    if f >= 8:
        return zero
    g = wp.vec3(0.0, 0.0, 0.0)
    if x >= 1 and x <= width - 2 and y >= 1 and y <= height - 2:
        if f < 4:
            g = points[i + 1] - points[i - 1]
        else:
            g = points[i + width] - points[i - width]
    if not finite3(g):
        return zero
    c = f % 4
    if c == 0:
        return wp.float64(1.0)
    return wp.float64(g[c - 1])


@wp.func
def _above(ii: wp.array(dtype=wp.float64), j: int, add: int) -> wp.float64:
    # The finished row's sum at j, or +0 (which leaves the row sum's bits as they are: a sum
    # that starts at +0 is never -0).
    if add == 1:
        return ii[j]
    return wp.float64(0.0)


@wp.func
def _row_sums_covariance(points: wp.array(dtype=wp.vec3), width: int, o: wp.vec3d, y: int,
                         ii: wp.array(dtype=wp.float64), add_row_above: int):
    # _row_sums for the covariance method, all ten channels from one load of the pixel: the same
    # additions in the same order as the channel-by-channel loop (a non-finite pixel adds zeros,
    # which leave a sum that starts at +0 unchanged). add_row_above = 1 also adds the finished row
    # above, I(y + 1, x) = I(y, x) + R(y, x), as the sequential plan's second pass would.
    base = (y + 1) * (width + 1) * NCH
    up = (width + 1) * NCH * add_row_above
    zero = wp.float64(0.0)
    n = zero
    sx = zero
    sy = zero
    sz = zero
    sxx = zero
    sxy = zero
    sxz = zero
    syy = zero
    syz = zero
    szz = zero
    for f in range(NCH):
        ii[base + f] = zero
    x = int(0)
    while x < width:
        p = points[y * width + x]
        if finite3(p):
            q = wp.vec3d(p) - o
            n = n + wp.float64(1.0)
            sx = sx + q[0]
            sy = sy + q[1]
            sz = sz + q[2]
            sxx = sxx + q[0] * q[0]
            sxy = sxy + q[0] * q[1]
            sxz = sxz + q[0] * q[2]
            syy = syy + q[1] * q[1]
            syz = syz + q[1] * q[2]
            szz = szz + q[2] * q[2]
        k = base + (x + 1) * NCH
        ii[k + 0] = _above(ii, k - up + 0, add_row_above) + n
        ii[k + 1] = _above(ii, k - up + 1, add_row_above) + sx
        ii[k + 2] = _above(ii, k - up + 2, add_row_above) + sy
        ii[k + 3] = _above(ii, k - up + 3, add_row_above) + sz
        ii[k + 4] = _above(ii, k - up + 4, add_row_above) + sxx
        ii[k + 5] = _above(ii, k - up + 5, add_row_above) + sxy
        ii[k + 6] = _above(ii, k - up + 6, add_row_above) + sxz
        ii[k + 7] = _above(ii, k - up + 7, add_row_above) + syy
        ii[k + 8] = _above(ii, k - up + 8, add_row_above) + syz
        ii[k + 9] = _above(ii, k - up + 9, add_row_above) + szz
        x += 1


@wp.func
def _row_sums(points: wp.array(dtype=wp.vec3), width: int, height: int, method: int, o: wp.vec3d, y: int,
              ii: wp.array(dtype=wp.float64)):
    # The row prefix sums R(y, x) into row y + 1 of ii, its column 0 zero.
    if method == 0:
        _row_sums_covariance(points, width, o, y, ii, 0)
        return
    base = (y + 1) * (width + 1) * NCH
    for f in range(NCH):
        ii[base + f] = wp.float64(0.0)
    x = int(0)
    while x < width:
        i = y * width + x
        k = base + (x + 1) * NCH
        for f in range(NCH):
            ii[k + f] = ii[k - NCH + f] + _feature(points, i, x, y, width, height, method, o, f)
        x += 1


@wp.kernel(enable_backward=False)
def _integral_seq(points: wp.array(dtype=wp.vec3), width: int, height: int, method: int, o: wp.vec3d,
                  ii: wp.array(dtype=wp.float64)):
    # ii is (H+1) x (W+1) x NCH, row 0 and column 0 zero. Row y+1 first receives
    # the row prefix sums R(y, x), then I(y+1, x) = I(y, x) + R(y, x): the same
    # additions, in the same order, as the parallel plan.
    up = (width + 1) * NCH
    x = int(0)
    while x < up:
        ii[x] = wp.float64(0.0)
        x += 1
    y = int(0)
    while y < height:
        if method == 0:
            _row_sums_covariance(points, width, o, y, ii, 1)
        else:
            _row_sums(points, width, height, method, o, y, ii)
            base = (y + 1) * up
            x = int(0)
            while x < up:
                ii[base + x] = ii[base - up + x] + ii[base + x]
                x += 1
        y += 1


@wp.kernel(enable_backward=False)
def _integral_rows(points: wp.array(dtype=wp.vec3), width: int, height: int, method: int, o: wp.vec3d,
                   ii: wp.array(dtype=wp.float64)):
    # Parallel plan, step 1: row prefix sums R(y, x) into row y + 1 (one thread per row);
    # the first thread also zeroes row 0.
    y = wp.tid()
    if y == 0:
        x = int(0)
        while x < (width + 1) * NCH:
            ii[x] = wp.float64(0.0)
            x += 1
    _row_sums(points, width, height, method, o, y, ii)


@wp.kernel(enable_backward=False)
def _integral_cols(width: int, height: int, ii: wp.array(dtype=wp.float64)):
    # Step 2: I(y+1, x) = I(y, x) + R(y, x), down each column (one thread per column x channel).
    t = wp.tid()
    W1 = width + 1
    col = t / NCH
    f = t % NCH
    y = int(1)
    while y <= height:
        k = (y * W1 + col) * NCH + f
        ii[k] = ii[k - W1 * NCH] + ii[k]
        y += 1


@wp.func
def _box(ii: wp.array(dtype=wp.float64), a: int, b: int, c: int, d: int, f: int) -> wp.float64:
    return ii[a + f] - ii[b + f] - ii[c + f] + ii[d + f]


@wp.func
def _smallest_eigenvector(a00: wp.float64, a01: wp.float64, a02: wp.float64, a11: wp.float64, a12: wp.float64,
                          a22: wp.float64) -> wp.vec4d:
    """(v, lambda_min) of a symmetric 3x3 matrix: closed-form eigenvalues (Smith 1961),
    eigenvector from the largest cross product of two rows of A - lambda I (as PCL's eigen33)."""
    scale = wp.max(wp.max(wp.max(wp.abs(a00), wp.abs(a01)), wp.max(wp.abs(a02), wp.abs(a11))),
                   wp.max(wp.abs(a12), wp.abs(a22)))
    if scale <= wp.float64(0.0):
        return wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0), wp.float64(0.0))
    inv = wp.float64(1.0) / scale  # one division: float64 divisions dominate this function on the CPU
    b00 = a00 * inv
    b01 = a01 * inv
    b02 = a02 * inv
    b11 = a11 * inv
    b12 = a12 * inv
    b22 = a22 * inv
    q = (b00 + b11 + b22) * wp.float64(0.3333333333333333)
    p1 = b01 * b01 + b02 * b02 + b12 * b12
    p2 = (b00 - q) * (b00 - q) + (b11 - q) * (b11 - q) + (b22 - q) * (b22 - q) + wp.float64(2.0) * p1
    lam = q
    if p2 > wp.float64(0.0):
        p = wp.sqrt(p2 * wp.float64(0.16666666666666666))
        ip = wp.float64(1.0) / p
        c00 = (b00 - q) * ip
        c11 = (b11 - q) * ip
        c22 = (b22 - q) * ip
        c01 = b01 * ip
        c02 = b02 * ip
        c12 = b12 * ip
        det = (c00 * (c11 * c22 - c12 * c12) - c01 * (c01 * c22 - c12 * c02) + c02 * (c01 * c12 - c11 * c02))
        r = wp.clamp(det * wp.float64(0.5), wp.float64(-1.0), wp.float64(1.0))
        phi = wp.acos(r) * wp.float64(0.3333333333333333)
        lam = q + wp.float64(2.0) * p * wp.cos(phi + wp.float64(2.0943951023931953))
    r0 = wp.vec3d(b00 - lam, b01, b02)
    r1 = wp.vec3d(b01, b11 - lam, b12)
    r2 = wp.vec3d(b02, b12, b22 - lam)
    v0 = wp.cross(r0, r1)
    v1 = wp.cross(r0, r2)
    v2 = wp.cross(r1, r2)
    d0 = wp.dot(v0, v0)
    d1 = wp.dot(v1, v1)
    d2 = wp.dot(v2, v2)
    v = v0
    dm = d0
    if d1 > dm:
        v = v1
        dm = d1
    if d2 > dm:
        v = v2
        dm = d2
    if dm <= wp.float64(0.0):
        return wp.vec4d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0), lam * scale)
    v = v / wp.sqrt(dm)
    return wp.vec4d(v[0], v[1], v[2], lam * scale)


@wp.kernel(enable_backward=False)
def _normals(points: wp.array(dtype=wp.vec3), dist: wp.array(dtype=wp.int32), ii: wp.array(dtype=wp.float64),
             width: int, height: int, method: int, smoothing: float, depth_dependent: int, border: int,
             wanted: wp.array(dtype=wp.uint8), all_wanted: int,
             normals: wp.array(dtype=wp.vec3), curvature: wp.array(dtype=float), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    W1 = width + 1
    while i < end:
        x = i % width
        y = i / width
        p = points[i]
        nv = wp.vec3(wp.nan, wp.nan, wp.nan)
        cv = float(wp.nan)
        smax = smoothing
        if depth_dependent == 1:
            smax = smoothing + p[2] / 10.0
        d = dist[i]
        inside = x >= border and x < width - border and y >= border and y < height - border
        if all_wanted == 0:
            inside = inside and wanted[i] != wp.uint8(0)
        if inside and finite1(p[2]) and d > 20 and smax > 2.0:
            s = wp.min(d / 10, int(wp.floor(smax)))
            x0 = wp.clamp(x - s / 2, 0, width)
            y0 = wp.clamp(y - s / 2, 0, height)
            x1 = wp.clamp(x - s / 2 + s, 0, width)
            y1 = wp.clamp(y - s / 2 + s, 0, height)
            ka = (y1 * W1 + x1) * NCH
            kb = (y0 * W1 + x1) * NCH
            kc = (y1 * W1 + x0) * NCH
            kd = (y0 * W1 + x0) * NCH
            if method == 0:
                cnt = _box(ii, ka, kb, kc, kd, 0)
                if cnt > wp.float64(0.0):
                    ic = wp.float64(1.0) / cnt
                    sx = _box(ii, ka, kb, kc, kd, 1)
                    sy = _box(ii, ka, kb, kc, kd, 2)
                    sz = _box(ii, ka, kb, kc, kd, 3)
                    c00 = _box(ii, ka, kb, kc, kd, 4) - sx * sx * ic
                    c01 = _box(ii, ka, kb, kc, kd, 5) - sx * sy * ic
                    c02 = _box(ii, ka, kb, kc, kd, 6) - sx * sz * ic
                    c11 = _box(ii, ka, kb, kc, kd, 7) - sy * sy * ic
                    c12 = _box(ii, ka, kb, kc, kd, 8) - sy * sz * ic
                    c22 = _box(ii, ka, kb, kc, kd, 9) - sz * sz * ic
                    e = _smallest_eigenvector(c00, c01, c02, c11, c12, c22)
                    v = wp.vec3(float(e[0]), float(e[1]), float(e[2]))
                    if wp.dot(v, p) > 0.0:
                        v = -v
                    nv = v
                    tr = c00 + c11 + c22
                    cv = 0.0
                    if e[3] > wp.float64(0.0) and tr > wp.float64(0.0):
                        cv = float(wp.abs(e[3] / tr))
            else:
                if _box(ii, ka, kb, kc, kd, 0) > wp.float64(0.0) and _box(ii, ka, kb, kc, kd, 4) > wp.float64(0.0):
                    gx = wp.vec3d(_box(ii, ka, kb, kc, kd, 1), _box(ii, ka, kb, kc, kd, 2),
                                  _box(ii, ka, kb, kc, kd, 3))
                    gy = wp.vec3d(_box(ii, ka, kb, kc, kd, 5), _box(ii, ka, kb, kc, kd, 6),
                                  _box(ii, ka, kb, kc, kd, 7))
                    c = wp.cross(gy, gx)
                    ln = wp.dot(c, c)
                    if ln > wp.float64(0.0):
                        c = c / wp.sqrt(ln)
                        v = wp.vec3(float(c[0]), float(c[1]), float(c[2]))
                        if wp.dot(v, p) > 0.0:
                            v = -v
                        nv = v
        normals[i] = nv
        curvature[i] = cv
        i += 1


class _Engine(ChunkedEngine):
    def run(self, points: Any, prm: NormalParams, mask: Any = None) -> NormalResult:
        c = self.cache
        pts = as_organized(points)
        h, w = pts.shape[:2]
        n = h * w
        if mask is None:
            wanted = c.get("wanted_dummy", 1, wp.uint8)
        else:
            m = np.ascontiguousarray(np.asarray(mask, dtype=np.uint8))
            if m.shape != (h, w):
                raise InputError(f"normals: mask {m.shape} does not match points {(h, w)}")
            wanted = to_device(c, "wanted", m.reshape(-1), wp.uint8)
        p_d = to_device(c, "points", pts.reshape(-1, 3), wp.vec3)
        lo_h, hi_h, _ = bounding_box(self, p_d, n, gpu_chunk=1)
        zmax = float(max(abs(lo_h[2]), abs(hi_h[2])))
        smax = prm.smoothing_size + (zmax / 10.0 if prm.depth_dependent_smoothing else 0.0)
        cap = (int(np.ceil(smax)) + 1) * 10
        dist = c.get("dist", n, wp.int32)
        self._launch(_depth_marks, n, [p_d, w, h, float(prm.max_depth_change_factor), cap, dist])
        if self.parallel:
            tmp = c.get("dist_tmp", n, wp.int32)
            src, dst = dist, tmp
            for _ in range(cap // 10 + 1):
                self._launch(_chamfer_relax, n, [src, dst, w, h])
                src, dst = dst, src
            dist = src
        else:
            self._launch_single(_chamfer_seq, [dist, w, h])
        method = 0 if prm.method == "covariance" else 1
        o_d = wp.vec3d(*(0.5 * (lo_h + hi_h)).tolist())  # centre: keeps second-order sums small
        ii = c.get("integral", (h + 1) * (w + 1) * NCH, wp.float64)
        if self.parallel:
            wp.launch(_integral_rows, dim=h, inputs=[p_d, w, h, method, o_d, ii], device=self.device)
            wp.launch(_integral_cols, dim=(w + 1) * NCH, inputs=[w, h, ii], device=self.device)
        else:
            self._launch_single(_integral_seq, [p_d, w, h, method, o_d, ii])
        normals = c.get("normals", n, wp.vec3)
        curvature = c.get("curvature", n, wp.float32)
        self._launch(_normals, n, [p_d, dist, ii, w, h, method, float(prm.smoothing_size),
                                   int(prm.depth_dependent_smoothing), int(prm.smoothing_size), wanted,
                                   int(mask is None), normals, curvature])
        return NormalResult(to_host(normals, n).reshape(h, w, 3), to_host(curvature, n).reshape(h, w))


_ENGINES = ThreadEngines()  # per device and thread


# ----------------------------------------------------------------------------- public API

class NormalEstimation:
    """``NormalEstimation(params, device)(points (H, W, 3), mask=None) -> NormalResult``.

    ``mask`` (H, W) bool, optional: the pixels that want a normal (PCL's indices);
    the others get NaN and cost nothing. The windows still read every pixel.
    """

    def __init__(self, params: NormalParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or NormalParams()
        self.device = resolve_device(device)
        self._engine = _Engine(self.device, _parallel)

    def __call__(self, points: Any, mask: Any = None) -> NormalResult:
        return self._engine.run(points, self.params, mask)


def estimate_normals(points: Any, params: NormalParams | None = None, device: str | None = None,
                     mask: Any = None) -> NormalResult:
    """One-shot :class:`NormalEstimation` (buffers shared per device and thread)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _Engine(dev)
    return eng.run(points, params or NormalParams(), mask)
