"""Two point sets that face each other (the halves of a joint): for every point of each, its
nearest point in the other set and the centroid shift of its own set around it, in one pass.

For point sets ``A`` and ``B`` and radii ``g`` (across) and ``r`` (along), each ``p in A``
gets

    nearest(p) = argmin_{q in B, |q - p| <= g} |q - p|        (ties: the lower index in B)
    shift(p)   = (1/|N(p)|) sum_{t in N(p)} t - p,   N(p) = {t in A : |t - p| <= r}

and each point of ``B`` the same with the roles swapped. The shift is taken only where a
nearest point exists (elsewhere it is 0): a point with nothing of the other set within ``g``
is not on the joint, and most of a half is not. It is the seam pipeline's rim-candidate
search (the paper's centroid-shift classifier on the points near the other half): four cell
grids (``A`` and ``B`` at edges ``g`` and ``r``, :mod:`~weldseam.kernels._grid`) and two
launches per frame, where a nearest-neighbour search and a centroid shift per half built a
grid for every call and uploaded their inputs each time.

Each search visits the 3 x 3 x 3 cells around the query in the grid's fixed order, as
:mod:`~weldseam.kernels.radius_search` does with the same cells, so the results equal that
module's ``nearest_neighbor`` and ``centroid_shift`` on the same sets (the sum of offsets in
the same order, hence the same float32 rounding).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, as_points, to_device, to_host
from weldseam.kernels._funcs import FLT_MAX, chunk_span, finite3
from weldseam.kernels._grid import CellGrid, GridView
from weldseam.kernels.device import resolve_device, warp
from weldseam.kernels.radius_search import grid_walk

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["FacingResult", "FacingSearch"]


@dataclass(frozen=True)
class FacingResult:
    """One set's side of :class:`FacingSearch`: ``distance (n,)`` float32 to the nearest point of
    the other set (``inf`` where none lies within the across radius), ``index (n,)`` int32 of it
    (-1 there), ``shift (n, 3)`` float32 centroid shift on the own set (0 where ``index`` is -1
    or no own point lies within the along radius)."""

    distance: np.ndarray
    index: np.ndarray
    shift: np.ndarray


@wp.kernel(enable_backward=False)
def _facing(across: GridView, along: GridView, queries: wp.array(dtype=wp.vec3), g2: float, r2: float,
            best_dist: wp.array(dtype=float), best_idx: wp.array(dtype=wp.int32), shift: wp.array(dtype=wp.vec3),
            n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        q = queries[i]
        bd = float(FLT_MAX)
        bi = int(-1)
        s = wp.vec3(0.0, 0.0, 0.0)
        cnt = int(0)
        if finite3(q):
            # (The walks of radius_search's nearest_neighbor and centroid_shift, hence their results.)
            unused_cnt, unused_s, bd, bi = grid_walk(across, q, i, g2, 0, 0, 1)
            if bi >= 0:
                cnt, s, unused_bd, unused_bi = grid_walk(along, q, i, r2, 0, 0, 0)
        if bi >= 0:
            best_dist[i] = wp.sqrt(bd)
        else:
            best_dist[i] = wp.inf
        best_idx[i] = bi
        if cnt > 0:
            shift[i] = s / float(cnt)
        else:
            shift[i] = wp.vec3(0.0, 0.0, 0.0)
        i += 1


def _check(radius: float, what: str) -> None:
    if not (np.isfinite(radius) and radius > 0):
        raise InputError(f"facing search: {what} must be a positive number of metres, got {radius}")


class FacingSearch(ChunkedEngine):
    """``FacingSearch(device)(a (n, 3), b (m, 3), across, along) -> (FacingResult of a, of b)``.

    ``across`` (m): how far the nearest point of the other set may lie; ``along`` (m): the
    centroid-shift radius on the own set. NaN points find nothing and are found by nothing.
    Its grids and buffers stay between calls (frames stream).
    """

    def __init__(self, device: str | None = None, *, _parallel: bool | None = None):
        super().__init__(resolve_device(device), _parallel)
        self._grids = {name: CellGrid(self.device, self.parallel, f"facing.{name}")
                       for name in ("a_across", "b_across", "a_along", "b_along")}

    def __call__(self, a: Any, b: Any, across: float, along: float) -> tuple[FacingResult, FacingResult]:
        _check(across, "across radius")
        _check(along, "along radius")
        c = self.cache
        a_d = to_device(c, "a", as_points(a, "a"), wp.vec3)
        b_d = to_device(c, "b", as_points(b, "b"), wp.vec3)
        g2 = float(np.float32(across) * np.float32(across))
        r2 = float(np.float32(along) * np.float32(along))
        out = []
        for name, own, other in (("a", a_d, b_d), ("b", b_d, a_d)):
            n = int(own.shape[0])
            dist = c.get(f"{name}.distance", n, float)
            idx = c.get(f"{name}.index", n, wp.int32)
            shift = c.get(f"{name}.shift", n, wp.vec3)
            if n and int(other.shape[0]):
                g_across = self._grids[("b" if name == "a" else "a") + "_across"].build(other, float(across))
                g_along = self._grids[name + "_along"].build(own, float(along))
                self._launch(_facing, n, [g_across.view, g_along.view, own, g2, r2, dist, idx, shift])
            elif n:
                dist.fill_(float("inf"))
                idx.fill_(-1)
                shift.zero_()
            out.append(FacingResult(to_host(dist, n), to_host(idx, n), to_host(shift, n).reshape(-1, 3)))
        return out[0], out[1]
