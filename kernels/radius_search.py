"""Fixed-radius neighbour search among a target set: centroid shift, counts, nearest neighbour.

Targets are binned into cubic cells of edge ``r`` and radix-sorted by cell
(:mod:`weldseam.kernels._grid`); a query visits the 27 cells around its own and
keeps the targets with ``|q - t| <= r``. One thread per query (the CPU walks the
queries in one loop); queries and targets may differ.

Small sets (``Q * T <= BRUTE_FORCE_PAIRS``, the seam pipeline's paths, centres and
rim pairs: tens to hundreds of points) skip the grid: each query tests every target
in index order. The grid's fixed cost (a bounding box read back to the host, a radix
sort and its column tables, about a dozen launches) is then more than the search,
and on a GPU the readback is a synchronisation. Counts and nearest neighbours are
the same either way; centroids are sums in another order (float32 rounding).

Centroid shift (the paper's edge cue): for a query ``q`` with neighbours
``N(q) = {t : |t - q| <= r}``

    centroid(q) = (1/|N(q)|) sum_{t in N(q)} t,    shift(q) = centroid(q) - q.

Points on a flat patch have a small shift; at a boundary or a crease the
centroid moves inside the surface and ``|shift|`` grows to about ``r/2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_points, chunk_size, to_device, to_host
from weldseam.kernels._funcs import FLT_MAX, chunk_span, finite3
from weldseam.kernels._grid import CellGrid, GridView, cell_windows, column_window, query_cell
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["CentroidShiftParams", "CentroidShiftResult", "CentroidShift", "nearest_neighbor",
           "radius_count", "ring_mean"]

BRUTE_FORCE_PAIRS = 1 << 16
"""Query-target pairs up to which a search tests every pair instead of building a grid."""


@dataclass(frozen=True)
class CentroidShiftParams:
    """Parameters of :class:`CentroidShift`.

    radius: neighbourhood radius in metres (PCL ``radiusSearch`` radius), default 0.01.
    max_neighbors: cap on neighbours per query, 0 = no cap (PCL ``max_nn``). The cap keeps
        the first ``max_neighbors`` found in the grid's fixed traversal order (cells
        ascending, targets in cell order), which is deterministic but not the nearest.
    exclude_self: leave the query itself out: with ``targets=None`` the target of the same
        index, with separate targets any target at distance exactly 0. Default False.
    """

    radius: float = 0.01
    max_neighbors: int = 0
    exclude_self: bool = False

    def __post_init__(self) -> None:
        # (Range checks shaped like every parameter class's: other fields, limits and words.)
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"centroid shift: radius must be a positive number of metres, got {self.radius}")
        if int(self.max_neighbors) < 0:
            raise InputError(f"centroid shift: max_neighbors must be >= 0, got {self.max_neighbors}")


@dataclass(frozen=True)
class CentroidShiftResult:
    """count (Q,) int32; centroid (Q,3) float32 (NaN where count is 0);
    shift (Q,3) float32 = centroid - query (0 where count is 0); shift_norm (Q,) float32."""

    count: np.ndarray
    centroid: np.ndarray
    shift: np.ndarray
    shift_norm: np.ndarray


# ----------------------------------------------------------------------------- kernel

@wp.func
def _store(o: int, q: wp.vec3, cnt: int, s: wp.vec3, bd: float, bi: int, count: wp.array(dtype=wp.int32),
           centroid: wp.array(dtype=wp.vec3), shift: wp.array(dtype=wp.vec3), shift_norm: wp.array(dtype=float),
           best_dist: wp.array(dtype=float), best_idx: wp.array(dtype=wp.int32)):
    # Query o's results from its neighbour count, sum of offsets and best squared distance.
    count[o] = cnt
    if cnt > 0:
        m = s / float(cnt)
        centroid[o] = q + m
        shift[o] = m
        shift_norm[o] = wp.length(m)
    else:
        centroid[o] = wp.vec3(wp.nan, wp.nan, wp.nan)
        shift[o] = wp.vec3(0.0, 0.0, 0.0)
        shift_norm[o] = 0.0
    if bi >= 0:
        best_dist[o] = wp.sqrt(bd)
    else:
        best_dist[o] = wp.inf
    best_idx[o] = bi


@wp.func
def _visit(g: GridView, m: int, d: wp.vec3, d2: float, inside: bool, max_nn: int, nearest: int, cnt: int,
           s: wp.vec3, bd: float, bi: int):
    # One grid candidate (sorted position m, offset d from the query) of the two grid
    # queries: the nearest so far (ties to the lower original index), then the capped,
    # branch-free count and sum. Returns the updated (cnt, s, bd, bi).
    if nearest != 0:
        j = g.idx[m]
        better = inside and (d2 < bd or (d2 == bd and j < bi))
        bd = wp.where(better, d2, bd)
        bi = wp.where(better, j, bi)
    if max_nn != 0:
        inside = inside and cnt < max_nn
    cnt += wp.where(inside, 1, 0)
    s += d * wp.where(inside, 1.0, 0.0)
    return cnt, s, bd, bi


@wp.func
def grid_walk(g: GridView, q: wp.vec3, i: int, r2: float, exclude: int, max_nn: int, nearest: int):
    """``(count, sum of offsets, best squared distance, best index)`` of the targets within
    ``sqrt(r2)`` of the finite query ``q`` (index ``i`` for ``exclude == 1``): the 3 x 3 x 3
    cells around it in a fixed order (columns by dx, dy; cells and targets ascending), so every
    device and every run visits the same neighbours in the same order. The candidate test is
    branch-free (selects): a mispredicted branch per candidate costs more than the test."""
    cnt = int(0)
    s = wp.vec3(0.0, 0.0, 0.0)
    bd = float(FLT_MAX)
    bi = int(-1)
    c = query_cell(g, q)
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            w = column_window(g, c[0] + wp.int64(dx), c[1] + wp.int64(dy), c[2])
            k = w[0]
            while k < w[1]:
                d = g.pos[k] - q
                d2 = wp.dot(d, d)
                inside = d2 <= r2
                if exclude == 1:
                    inside = inside and g.idx[k] != i
                if exclude == 2:
                    inside = inside and d2 > 0.0
                cnt, s, bd, bi = _visit(g, k, d, d2, inside, max_nn, nearest, cnt, s, bd, bi)
                k += 1
    return cnt, s, bd, bi


@wp.kernel(enable_backward=False)
def _radius_query(g: GridView, queries: wp.array(dtype=wp.vec3), r2: float, exclude: int, max_nn: int,
                  nearest: int, count: wp.array(dtype=wp.int32), centroid: wp.array(dtype=wp.vec3),
                  shift: wp.array(dtype=wp.vec3), shift_norm: wp.array(dtype=float),
                  best_dist: wp.array(dtype=float), best_idx: wp.array(dtype=wp.int32), n: int, chunk: int):
    # One query per element (grid_walk).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        q = queries[i]
        cnt = int(0)
        s = wp.vec3(0.0, 0.0, 0.0)
        bd = float(FLT_MAX)
        bi = int(-1)
        if finite3(q):
            cnt, s, bd, bi = grid_walk(g, q, i, r2, exclude, max_nn, nearest)
        _store(i, q, cnt, s, bd, bi, count, centroid, shift, shift_norm, best_dist, best_idx)
        i += 1


@wp.kernel(enable_backward=False)
def _radius_query_cells(g: GridView, cell_start: wp.array(dtype=wp.int32), r2: float, exclude: int,
                        max_nn: int, nearest: int, win: wp.array(dtype=wp.int32),
                        count: wp.array(dtype=wp.int32), centroid: wp.array(dtype=wp.vec3),
                        shift: wp.array(dtype=wp.vec3), shift_norm: wp.array(dtype=float),
                        best_dist: wp.array(dtype=float), best_idx: wp.array(dtype=wp.int32), n: int, chunk: int):
    # Queries are the targets: walk them cell by cell, so the 9 column windows
    # are found once per cell (kept in this thread's slice of ``win``) and the
    # candidates of neighbouring queries are the same, cache-hot targets. The
    # visiting order per query equals _radius_query's, hence the same results.
    t = wp.tid()
    c, end = chunk_span(t, chunk, n)
    wb = t * 18
    while c < end:
        k0, k1 = cell_windows(g, cell_start, c, 0, win, wb)  # all 9 columns, in _radius_query's order
        k = k0
        while k < k1:
            q = g.pos[k]
            cnt = int(0)
            s = wp.vec3(0.0, 0.0, 0.0)
            bd = float(FLT_MAX)
            bi = int(-1)
            j = int(0)
            while j < 9:
                m = win[wb + 2 * j]
                e = win[wb + 2 * j + 1]
                while m < e:
                    d = g.pos[m] - q
                    d2 = wp.dot(d, d)
                    inside = d2 <= r2
                    if exclude != 0:
                        inside = inside and m != k
                    cnt, s, bd, bi = _visit(g, m, d, d2, inside, max_nn, nearest, cnt, s, bd, bi)
                    m += 1
                j += 1
            o = g.idx[k]
            _store(o, q, cnt, s, bd, bi, count, centroid, shift, shift_norm, best_dist, best_idx)
            k += 1
        c += 1


@wp.kernel(enable_backward=False)
def _radius_query_all(targets: wp.array(dtype=wp.vec3), n_targets: int, queries: wp.array(dtype=wp.vec3),
                      r2: float, exclude: int, nearest: int, count: wp.array(dtype=wp.int32),
                      centroid: wp.array(dtype=wp.vec3), shift: wp.array(dtype=wp.vec3),
                      shift_norm: wp.array(dtype=float), best_dist: wp.array(dtype=float),
                      best_idx: wp.array(dtype=wp.int32), n: int, chunk: int):
    # _radius_query without the grid: every target, in index order (a strict ``<``
    # keeps the lower index on ties). NaN targets fail ``d2 <= r2`` and drop out.
    # (No max_nn cap: its result depends on the grid's visiting order.) Its opening,
    # a query's empty accumulators, is _radius_query's: a Warp kernel cannot take the
    # neighbour walk (grid windows or every target) as a function argument.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        q = queries[i]
        cnt = int(0)
        s = wp.vec3(0.0, 0.0, 0.0)
        bd = float(FLT_MAX)
        bi = int(-1)
        if finite3(q):
            for j in range(n_targets):
                d = targets[j] - q
                d2 = wp.dot(d, d)
                inside = d2 <= r2
                if exclude == 1:
                    inside = inside and j != i
                if exclude == 2:
                    inside = inside and d2 > 0.0
                if nearest != 0:
                    better = inside and d2 < bd
                    bd = wp.where(better, d2, bd)
                    bi = wp.where(better, j, bi)
                if inside:  # (a NaN target's d would poison a branch-free sum)
                    cnt += 1
                    s += d
        _store(i, q, cnt, s, bd, bi, count, centroid, shift, shift_norm, best_dist, best_idx)
        i += 1


@wp.kernel(enable_backward=False)
def _nan_queries(queries: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32),
                 centroid: wp.array(dtype=wp.vec3), shift: wp.array(dtype=wp.vec3),
                 shift_norm: wp.array(dtype=float), best_dist: wp.array(dtype=float),
                 best_idx: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if not finite3(queries[i]):
            _store(i, queries[i], 0, wp.vec3(0.0, 0.0, 0.0), float(FLT_MAX), -1, count, centroid, shift, shift_norm,
                   best_dist, best_idx)
        i += 1


@wp.func
def _ring_store(i: int, cnt: int, s: wp.vec3, count: wp.array(dtype=wp.int32), mean: wp.array(dtype=wp.vec3)):
    count[i] = cnt
    if cnt > 0:
        mean[i] = s / float(cnt)
    else:
        mean[i] = wp.vec3(wp.nan, wp.nan, wp.nan)


@wp.func
def _ring_add(d: wp.vec3, values: wp.array(dtype=wp.vec3), j: int, r0sq: float, r1sq: float, cnt: int,
              s: wp.vec3):
    # One target at offset d from the query: its value counts when r0 <= |d| <= r1 and it is finite.
    d2 = wp.dot(d, d)
    if d2 >= r0sq and d2 <= r1sq:
        v = values[j]
        if finite3(v):
            return cnt + 1, s + v
    return cnt, s


@wp.kernel(enable_backward=False)
def _ring_mean(g: GridView, values: wp.array(dtype=wp.vec3), queries: wp.array(dtype=wp.vec3), r0sq: float,
               r1sq: float, count: wp.array(dtype=wp.int32), mean: wp.array(dtype=wp.vec3), n: int, chunk: int):
    # grid_walk's cells and order, summing the targets' values where r0 <= |t - q| <= r1 (its
    # column loop written again: a Warp kernel cannot take the per-target step as an argument).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        q = queries[i]
        cnt = int(0)
        s = wp.vec3(0.0, 0.0, 0.0)
        if finite3(q):
            c = query_cell(g, q)
            for dx in range(-1, 2):
                for dy in range(-1, 2):
                    w = column_window(g, c[0] + wp.int64(dx), c[1] + wp.int64(dy), c[2])
                    k = w[0]
                    while k < w[1]:
                        cnt, s = _ring_add(g.pos[k] - q, values, g.idx[k], r0sq, r1sq, cnt, s)
                        k += 1
        _ring_store(i, cnt, s, count, mean)
        i += 1


@wp.kernel(enable_backward=False)
def _ring_mean_all(targets: wp.array(dtype=wp.vec3), values: wp.array(dtype=wp.vec3), n_targets: int,
                   queries: wp.array(dtype=wp.vec3), r0sq: float, r1sq: float, count: wp.array(dtype=wp.int32),
                   mean: wp.array(dtype=wp.vec3), n: int, chunk: int):
    # _ring_mean without the grid: every target in index order (NaN targets fail both tests).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        q = queries[i]
        cnt = int(0)
        s = wp.vec3(0.0, 0.0, 0.0)
        if finite3(q):
            for j in range(n_targets):
                cnt, s = _ring_add(targets[j] - q, values, j, r0sq, r1sq, cnt, s)
        _ring_store(i, cnt, s, count, mean)
        i += 1


class _Engine(ChunkedEngine):
    """Grid and output buffers of the radius search on one device."""

    def __init__(self, device: str, parallel: bool | None = None):
        super().__init__(device, parallel)
        self.grid = CellGrid(device, self.parallel, "targets")
        self.cache = self.grid.cache

    def query(self, queries: Any, targets: Any, radius: float, exclude: int = 0, max_nn: int = 0,
              nearest: bool = False) -> dict:
        c = self.cache
        q_d = to_device(c, "queries", as_points(queries, "queries"), wp.vec3)
        t_d = q_d if targets is None else to_device(c, "targets", as_points(targets, "targets"), wp.vec3)
        nq = int(q_d.shape[0])
        nt = int(t_d.shape[0])
        brute = nq * nt <= BRUTE_FORCE_PAIRS and max_nn == 0
        if not brute:
            self.grid.build(t_d, float(radius))
        out = {
            "count": c.get("count", nq, wp.int32), "centroid": c.get("centroid", nq, wp.vec3),
            "shift": c.get("shift", nq, wp.vec3), "shift_norm": c.get("shift_norm", nq, float),
            "distance": c.get("distance", nq, float), "index": c.get("index", nq, wp.int32),
        }
        r2 = float(np.float32(radius) * np.float32(radius))
        outs = [out["count"], out["centroid"], out["shift"], out["shift_norm"], out["distance"], out["index"]]
        if brute:
            self._launch(_radius_query_all, nq, [t_d, nt, q_d, r2, int(exclude), int(nearest), *outs])
        elif nq and targets is None:
            # Same set: query cell by cell (finite queries), then mark the NaN ones.
            starts, n_cells = self.grid.cells()
            if n_cells:
                chunk = chunk_size("cuda" if self.parallel else self.device, n_cells)
                threads = (n_cells + chunk - 1) // chunk
                win = c.get("windows", 18 * threads, wp.int32)
                wp.launch(_radius_query_cells, dim=threads, device=self.device,
                          inputs=[self.grid.view, starts, r2, int(exclude != 0), int(max_nn), int(nearest), win,
                                  *outs, n_cells, chunk])
            self._launch(_nan_queries, nq, [q_d, *outs])
        else:
            self._launch(_radius_query, nq, [self.grid.view, q_d, r2, int(exclude), int(max_nn), int(nearest), *outs])
        return out

    def ring_mean(self, queries: Any, targets: Any, values: Any, r_inner: float, r_outer: float
                  ) -> tuple[Any, Any]:
        c = self.cache
        q_d = to_device(c, "queries", as_points(queries, "queries"), wp.vec3)
        t_d = to_device(c, "targets", as_points(targets, "targets"), wp.vec3)
        v_d = to_device(c, "values", as_points(values, "values"), wp.vec3)
        nq, nt = int(q_d.shape[0]), int(t_d.shape[0])
        if int(v_d.shape[0]) != nt:
            raise InputError(f"ring mean: {int(v_d.shape[0])} values for {nt} targets")
        count, mean = c.get("ring.count", nq, wp.int32), c.get("ring.mean", nq, wp.vec3)
        r0sq = float(np.float32(r_inner) * np.float32(r_inner))
        r1sq = float(np.float32(r_outer) * np.float32(r_outer))
        if nq * nt <= BRUTE_FORCE_PAIRS:
            self._launch(_ring_mean_all, nq, [t_d, v_d, nt, q_d, r0sq, r1sq, count, mean])
        else:
            self.grid.build(t_d, float(r_outer))
            self._launch(_ring_mean, nq, [self.grid.view, v_d, q_d, r0sq, r1sq, count, mean])
        return count, mean


_ENGINES = ThreadEngines()  # per device and thread


def _engine(device: str | None) -> _Engine:
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _Engine(dev)
    return eng


# ----------------------------------------------------------------------------- public API

class CentroidShift:
    """``CentroidShift(params, device)(queries, targets=None)``: see the module docstring.

    ``targets=None`` searches the queries themselves. NaN queries get count 0; NaN
    targets are ignored.
    """

    def __init__(self, params: CentroidShiftParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or CentroidShiftParams()
        self.device = resolve_device(device)
        self._engine = _Engine(self.device, _parallel)

    def __call__(self, queries: Any, targets: Any = None) -> CentroidShiftResult:
        prm = self.params
        exclude = 0 if not prm.exclude_self else (1 if targets is None else 2)
        out = self._engine.query(queries, targets, prm.radius, exclude, int(prm.max_neighbors))
        n = out["count"].shape[0]
        return CentroidShiftResult(to_host(out["count"], n), to_host(out["centroid"], n).reshape(-1, 3),
                                   to_host(out["shift"], n).reshape(-1, 3), to_host(out["shift_norm"], n))


def nearest_neighbor(queries: Any, targets: Any, max_radius: float, device: str | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest target of each query within ``max_radius`` metres.

    Returns ``(distance (Q,) float32, index (Q,) int32)``: ``inf`` and ``-1`` where no
    target lies within ``max_radius``. Ties go to the lower target index. The grid's
    cells are ``max_radius`` wide, so the cost grows with ``max_radius^3`` times the
    target density: pass the largest distance you care about, not more.
    """
    _check_radius(max_radius, "nearest_neighbor: max_radius")
    out = _engine(device).query(queries, targets, max_radius, nearest=True)
    n = out["index"].shape[0]
    return to_host(out["distance"], n), to_host(out["index"], n)


def centroid_shift(queries: Any, targets: Any, radius: float, device: str | None = None) -> np.ndarray:
    """Shift (Q, 3) float32 from each query to the centroid of the targets within ``radius``
    metres (0 where there are none): :class:`CentroidShift` on the per-device (and thread) shared
    engine, for callers whose radius changes from frame to frame."""
    _check_radius(radius, "centroid_shift: radius")
    out = _engine(device).query(queries, targets, radius)
    return to_host(out["shift"], out["shift"].shape[0]).reshape(-1, 3)


def radius_count(queries: Any, targets: Any, radius: float, device: str | None = None) -> np.ndarray:
    """Number of targets within ``radius`` metres of each query, (Q,) int32."""
    _check_radius(radius, "radius_count: radius")
    out = _engine(device).query(queries, targets, radius)
    return to_host(out["count"], out["count"].shape[0])


def ring_mean(queries: Any, targets: Any, values: Any, r_inner: float, r_outer: float,
              device: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the ``values (T, 3)`` of the targets whose distance to each query lies in
    ``[r_inner, r_outer]`` metres (an annulus: what lies beside a query, not at it), and their
    number: ``(count (Q,) int32, mean (Q, 3) float32)``, NaN where there are none. Targets
    with a NaN value are left out. (The weld path's torch direction: the surface normals of
    each half beside the joint, past the rim rows whose normals straddle the gap's edge.)"""
    _check_radius(r_outer, "ring_mean: r_outer")
    if not (np.isfinite(r_inner) and 0 <= r_inner <= r_outer):
        raise InputError(f"ring_mean: r_inner must be in [0, r_outer], got {r_inner}")
    count, mean = _engine(device).ring_mean(queries, targets, values, r_inner, r_outer)
    n = count.shape[0]
    return to_host(count, n), to_host(mean, n).reshape(-1, 3)


def _check_radius(r: float, what: str) -> None:
    if not (np.isfinite(r) and r > 0):
        raise InputError(f"{what} must be a positive number of metres, got {r}")
