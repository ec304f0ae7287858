"""Warp kernels and launch plans of :mod:`weldseam.kernels.organized_components`.

Kept apart from the public module so that importing the package (and its
``organized_components`` function, which shares the module's name) does not
start Warp.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, as_organized, to_device, to_host
from weldseam.kernels._components import iota, rank_components
from weldseam.kernels._funcs import chunk_span, finite3, uf_union
from weldseam.kernels.device import warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile


# ----------------------------------------------------------------------------- kernel

@wp.func
def _join(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8), parent: wp.array(dtype=wp.int32),
          a: int, b: int, pa: wp.vec3, thr: float, depth_factor: float):
    if valid[b] != wp.uint8(0):
        pb = points[b]
        d = pa - pb
        lim = wp.max(thr, depth_factor * 0.5 * (pa[2] + pb[2]))
        if wp.dot(d, d) < lim * lim:
            uf_union(parent, a, b)


@wp.kernel(enable_backward=False)
def _pixel_unions(points: wp.array(dtype=wp.vec3), valid: wp.array(dtype=wp.uint8),
                  parent: wp.array(dtype=wp.int32), width: int, height: int, thr: float, depth_factor: float,
                  eight: int, n: int, chunk: int):
    # Each pixel joins its right and lower neighbours (and both lower diagonals
    # with 8-connectivity): every grid edge is tested once.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if valid[i] != wp.uint8(0):
            pa = points[i]
            x = i % width
            y = i / width
            if x + 1 < width:
                _join(points, valid, parent, i, i + 1, pa, thr, depth_factor)
            if y + 1 < height:
                _join(points, valid, parent, i, i + width, pa, thr, depth_factor)
                if eight == 1:
                    if x + 1 < width:
                        _join(points, valid, parent, i, i + width + 1, pa, thr, depth_factor)
                    if x > 0:
                        _join(points, valid, parent, i, i + width - 1, pa, thr, depth_factor)
        i += 1


# (A chunked kernel: its head and loop are every chunked kernel's, see _funcs.chunk_span;
# a Warp kernel cannot take its body as an argument.)
@wp.kernel(enable_backward=False)
def _valid_nodes(points: wp.array(dtype=wp.vec3), mask: wp.array(dtype=wp.uint8), valid: wp.array(dtype=wp.uint8),
                 n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        v = wp.uint8(0)
        if mask[i] != wp.uint8(0) and finite3(points[i]):
            v = wp.uint8(1)
        valid[i] = v
        i += 1


class _Engine(ChunkedEngine):
    def run(self, points: Any, mask: Any, prm: Any) -> tuple[np.ndarray, np.ndarray]:
        c = self.cache
        pts = as_organized(points)
        h, w = pts.shape[:2]
        n = h * w
        m = np.ones((h, w), np.uint8) if mask is None else np.ascontiguousarray(np.asarray(mask), np.uint8)
        if m.shape != (h, w):
            raise InputError(f"organized components: mask {m.shape} does not match points {(h, w)}")
        p_d = to_device(c, "points", pts.reshape(-1, 3), wp.vec3)
        m_d = to_device(c, "mask", m.reshape(-1), wp.uint8)
        valid = c.get("valid", n, wp.uint8)
        self._launch(_valid_nodes, n, [p_d, m_d, valid])
        parent = c.get("parent", n, wp.int32)
        wp.copy(parent, iota(c, n))
        self._launch(_pixel_unions, n, [p_d, valid, parent, w, h, float(prm.distance_threshold),
                                        float(prm.depth_factor), int(prm.connectivity == 8)])
        labels = c.full("labels", n, wp.int32, -1)
        sizes = rank_components(c, self._launch, parent, iota(c, n), n, n, int(prm.min_size), prm.max_size,
                                labels, valid, host=self.device == "cpu" and not self.parallel, identity=True)
        return to_host(labels, n).reshape(h, w), sizes
