"""How long labelled point sets run within reach of each other: one grid pass for all pairs.

For points ``p_i`` with labels ``l_i`` in ``[0, K)`` (``-1``: ignored) and a list
of query indices, the result is the ``K x K`` matrix

    C[a, b] = #{ queries q with l_q = a : some p_i with l_i = b lies within r of p_q },  a != b,

``C[a, a] = 0``. With the queries every ``s``-th point of each label, ``s (C[a, b] +
C[b, a])`` measures how long two parts face each other within ``r`` (the seam
pipeline's choice of the two workpiece halves), for every pair at once, where a
nearest-neighbour search per pair would build ``K (K - 1)`` grids and look for the
nearest point instead of any.

For each label ``b`` a cell grid of edge ``r`` (:mod:`~weldseam.kernels._grid`) over
``b``'s points alone, all ``K`` of them in one sorted array (``CellGrid.build_labelled``:
one bounding box, one sort and one column table); every query walks, for each other label
``b``, the 3 x 3 x 3 cells around it in ``b``'s grid until the first point within ``r`` and,
if there is one, adds one to ``C[a, b]``. One grid and one launch in all, each walk
stopping early; ``K <= 32``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, as_points, is_warp_array, to_device, to_host
from weldseam.kernels._grid import CellGrid, GridView, column_window, query_cell_of
from weldseam.kernels._funcs import chunk_span, finite3
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

MAX_LABELS = 32

__all__ = ["LabelProximity", "label_proximity"]


def _check(radius: float, n_labels: int) -> None:
    if not (np.isfinite(radius) and radius > 0):
        raise InputError(f"label proximity: radius must be a positive number of metres, got {radius}")
    if not 1 <= n_labels <= MAX_LABELS:
        raise InputError(f"label proximity: n_labels must be 1-{MAX_LABELS}, got {n_labels}")


@wp.kernel(enable_backward=False)
def _reaches(g: GridView, points: wp.array(dtype=wp.vec3), labels: wp.array(dtype=wp.int32),
             queries: wp.array(dtype=wp.int32), r2: float, k_labels: int, counts: wp.array(dtype=wp.int32),
             n: int, chunk: int):
    # g holds each label's points in a block of its own: a query walks every other label's
    # block and stops at the first of its points within reach (existence, not the nearest,
    # is what counts).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        qi = queries[i]
        own = labels[qi]
        q = points[qi]
        if own >= 0 and own < k_labels and finite3(q):
            target = int(0)
            while target < k_labels:
                if target != own:
                    c = query_cell_of(g, q, target)
                    hit = bool(False)
                    j = int(0)
                    while j < 9 and not hit:
                        w = column_window(g, c[0] + wp.int64(j / 3 - 1), c[1] + wp.int64(j % 3 - 1), c[2])
                        k = w[0]
                        while k < w[1] and not hit:
                            d = g.pos[k] - q
                            if wp.dot(d, d) <= r2:
                                hit = True
                            k += 1
                        j += 1
                    if hit:
                        wp.atomic_add(counts, own * k_labels + target, 1)
                target += 1
        i += 1


class LabelProximity(ChunkedEngine):
    """``LabelProximity(device)(points (N, 3), labels (N,), queries (Q,), radius, n_labels) -> (K, K)``.

    ``queries`` are indices into ``points``; the result (int64) is ``C`` of the module
    docstring. The grid and buffers stay between calls (frames stream).
    """

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)
        self.grid = CellGrid(self.device, self.parallel, "proximity")

    def __call__(self, points: Any, labels: Any, queries: Any, radius: float, n_labels: int) -> np.ndarray:
        _check(radius, n_labels)
        pts = as_points(points)
        lab = np.ascontiguousarray(np.asarray(labels, dtype=np.int32).reshape(-1))
        qry = np.ascontiguousarray(np.asarray(queries, dtype=np.int32).reshape(-1))
        n = int(pts.shape[0])
        if lab.shape[0] != n:
            raise InputError(f"label proximity: {lab.shape[0]} labels for {n} points")
        if len(qry) and (qry.min() < 0 or qry.max() >= n):
            raise InputError("label proximity: query indices must index the points")
        c = self.grid.cache
        p_d = to_device(c, "points", pts, wp.vec3)
        l_d = to_device(c, "labels", lab, wp.int32)
        q_d = to_device(c, "queries", qry, wp.int32)
        k = int(n_labels)
        counts = c.zeros("counts", k * k, wp.int32)
        if n and len(qry):
            r2 = float(np.float32(radius) * np.float32(radius))
            host = pts.numpy().reshape(-1, 3) if is_warp_array(pts) else pts
            labelled = int(np.count_nonzero((lab >= 0) & (lab < k) & np.isfinite(host).all(axis=1)))
            if labelled:
                self.grid.build_labelled(p_d, l_d, k, labelled, float(radius))
                self._launch(_reaches, len(qry), [self.grid.view, p_d, l_d, q_d, r2, k, counts], gpu_chunk=1)
        return to_host(counts).reshape(k, k).astype(np.int64)


def label_proximity(points: Any, labels: Any, queries: Any, radius: float, n_labels: int,
                    device: str | None = None) -> np.ndarray:
    """One-shot :class:`LabelProximity`."""
    return LabelProximity(device)(points, labels, queries, radius, n_labels)
