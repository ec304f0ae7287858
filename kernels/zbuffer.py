"""First-surface z-buffer of a cloud seen by a pinhole camera, and the fill of one-pixel holes.

A merged scan has no sensor: a virtual camera over it (``seam._scan_view``) turns it into
an organized image. For camera-frame points ``q_i`` (metres, z along the view) the pixel is
``u = rint(q_x f_x / q_z + c_x)``, ``v = rint(q_y f_y / q_z + c_y)`` (points with ``q_z <= 1 mm``
or outside the ``W x H`` image are dropped). Per pixel, ``z_near`` is the nearest depth
that lands there; the pixel holds the mean of its points with ``q_z - z_near <= surface_depth``
(the surface a camera would see, with the noise of a merged scan's several points per pixel
averaged; not the surfaces behind it), and its owner is the last of its nearest points in
input order.

:meth:`ZBuffer.fill_single_holes` closes one-pixel holes (a missing scan line): an empty
pixel between two opposite valid neighbours (right-left, down-up and both diagonals, in
that order) whose depths differ by less than ``tol`` gets their midpoint; of several such
pairs the one of least depth difference (the first of equal ones). Only the unfilled image
is read, so a fill never feeds another.

Three chunked passes and one for the fill. On the CPU's serial plan the sums accumulate
in input order in float64, as ``np.bincount`` does: the image is the NumPy formulation's,
bit for bit. On CUDA the atomic float64 sums may round in another order (a few ulp).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, to_device, to_host
from weldseam.kernels._funcs import chunk_span, finite1, forward_step
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["ZBuffer", "zbuffer"]


@wp.kernel(enable_backward=False)
def _nearest_depth(q: wp.array(dtype=wp.vec3), fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                   pix: wp.array(dtype=wp.int32), z_near: wp.array(dtype=float), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        p = q[i]
        k = int(-1)
        if p[2] > 1.0e-3:
            u = wp.rint(p[0] * (fx / p[2]) + cx)
            v = wp.rint(p[1] * (fy / p[2]) + cy)
            if u >= 0.0 and u < float(width) and v >= 0.0 and v < float(height):
                k = int(v) * width + int(u)
                wp.atomic_min(z_near, k, p[2])
        pix[i] = wp.int32(k)
        i += 1


@wp.kernel(enable_backward=False)
def _accumulate(q: wp.array(dtype=wp.vec3), pix: wp.array(dtype=wp.int32), z_near: wp.array(dtype=float),
                surface_depth: float, count: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.vec3d),
                last: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        k = int(pix[i])
        if k >= 0:
            p = q[i]
            near = z_near[k]
            if p[2] - near <= surface_depth:
                wp.atomic_add(count, k, 1)
                wp.atomic_add(sums, k, wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2])))
                if p[2] == near:
                    wp.atomic_max(last, k, wp.int32(i))
        i += 1


@wp.kernel(enable_backward=False)
def _resolve(count: wp.array(dtype=wp.int32), sums: wp.array(dtype=wp.vec3d), last: wp.array(dtype=wp.int32),
             index: wp.array(dtype=wp.int64), grid: wp.array(dtype=wp.vec3), owner: wp.array(dtype=wp.int64),
             n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        c = count[i]
        if c > 0:
            s = sums[i]
            m = wp.float64(c)
            grid[i] = wp.vec3(float(s[0] / m), float(s[1] / m), float(s[2] / m))
        else:
            grid[i] = wp.vec3(wp.nan, wp.nan, wp.nan)
        j = last[i]
        if j >= 0:
            owner[i] = index[j]
        else:
            owner[i] = wp.int64(-1)
        i += 1


@wp.func
def _depth_at(grid: wp.array(dtype=wp.vec3), v: int, u: int, width: int, height: int):
    if v < 0 or v >= height or u < 0 or u >= width:
        return float(wp.nan)
    return grid[v * width + u][2]


@wp.kernel(enable_backward=False)
def _fill(grid: wp.array(dtype=wp.vec3), width: int, height: int, tol: float, out: wp.array(dtype=wp.vec3),
          filled: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        g = grid[i]
        out[i] = g
        if not finite1(g[2]):
            v = i / width
            u = i - v * width
            best = float(wp.inf)
            fill = wp.vec3(0.0, 0.0, 0.0)
            for k in range(4):
                dv, du = forward_step(k)  # right-left, down-up and both diagonals
                za = _depth_at(grid, v - dv, u - du, width, height)
                zb = _depth_at(grid, v + dv, u + du, width, height)
                dz = wp.abs(za - zb)
                if dz < tol and dz < best:
                    best = dz
                    fill = 0.5 * (grid[(v - dv) * width + u - du] + grid[(v + dv) * width + u + du])
            if best < float(wp.inf):
                out[i] = fill
                wp.atomic_add(filled, 0, 1)
        i += 1


class ZBuffer(ChunkedEngine):
    """``ZBuffer(device)(q (M, 3), index (M,), width, height, fx, fy, cx, cy, surface_depth)
    -> (grid (H, W, 3) float32 NaN empty, owner (H*W,) int64 -1 empty)``, and
    ``.fill_single_holes(grid, tol) -> (grid, filled)``."""

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)

    def __call__(self, q: Any, index: Any, width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                 surface_depth: float) -> tuple[np.ndarray, np.ndarray]:
        pts = np.ascontiguousarray(np.asarray(q, dtype=np.float32))
        idx = np.ascontiguousarray(np.asarray(index, dtype=np.int64))
        if pts.ndim != 2 or pts.shape[1] != 3 or idx.shape != (len(pts),):
            raise InputError(f"z-buffer: need points M x 3 and M indices, got {pts.shape} and {idx.shape}")
        if not (width >= 1 and height >= 1 and fx > 0 and fy > 0):
            raise InputError(f"z-buffer: bad camera {width} x {height}, fx {fx}, fy {fy}")
        m, n_pix = len(pts), int(width) * int(height)
        c = self.cache
        q_d = to_device(c, "q", pts, wp.vec3)
        idx_d = to_device(c, "index", idx, wp.int64)
        pix = c.get("pix", m, wp.int32)
        z_near = c.full("z_near", n_pix, wp.float32, np.inf)
        count = c.zeros("count", n_pix, wp.int32)
        sums = c.zeros("sums", n_pix, wp.vec3d)
        last = c.full("last", n_pix, wp.int32, -1)
        grid = c.get("grid", n_pix, wp.vec3)
        owner = c.get("owner", n_pix, wp.int64)
        self._launch(_nearest_depth, m, [q_d, float(fx), float(fy), float(cx), float(cy), int(width), int(height),
                                         pix, z_near])
        self._launch(_accumulate, m, [q_d, pix, z_near, float(surface_depth), count, sums, last])
        self._launch(_resolve, n_pix, [count, sums, last, idx_d, grid, owner])
        return to_host(grid, n_pix).reshape(int(height), int(width), 3), to_host(owner, n_pix)

    def fill_single_holes(self, grid: Any, tol: float) -> tuple[np.ndarray, int]:
        g = np.ascontiguousarray(np.asarray(grid, dtype=np.float32))
        if g.ndim != 3 or g.shape[2] != 3:
            raise InputError(f"z-buffer: grid must be H x W x 3, got shape {g.shape}")
        h, w = g.shape[:2]
        c = self.cache
        g_d = to_device(c, "fill.grid", g.reshape(-1, 3), wp.vec3)
        out = c.get("fill.out", h * w, wp.vec3)
        filled = c.zeros("fill.count", 1, wp.int32)
        self._launch(_fill, h * w, [g_d, w, h, float(tol), out, filled])
        return to_host(out, h * w).reshape(h, w, 3), int(filled.numpy()[0])


_ENGINES = ThreadEngines()  # per device and thread


def zbuffer(device: str | None = "cpu") -> ZBuffer:
    """The shared :class:`ZBuffer` of ``device`` and the calling thread (its buffers serve every view of every scan)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = ZBuffer(dev)
    return eng
