"""Euclidean clustering (PCL's ``EuclideanClusterExtraction``) as connected components.

Two points are neighbours when ``|p_i - p_j| < tolerance``; clusters are the
connected components of that graph. Neighbours come from the sorted cell grid
of :mod:`weldseam.kernels._grid` with cells of edge ``tolerance``; each pair is
tested once, from its earlier point in cell order. Components come from a
union-find that hooks the larger root onto the smaller with a compare-and-swap
(safe with thousands of GPU threads, trivially so on the CPU's one thread),
then every point jumps to its root. The cost is linear in the number of
neighbour pairs instead of PCL's per-point kd-tree queries.

Labels are ranked by cluster size: 0 is the largest cluster, 1 the next, ...
(ties: the cluster holding the lowest point index first). Points of clusters
outside ``[min_cluster_size, max_cluster_size]`` and NaN points get -1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_points, chunk_size, to_device, to_host
from weldseam.kernels._components import iota, rank_components
from weldseam.kernels._funcs import chunk_span, uf_union
from weldseam.kernels._grid import CellGrid, GridView, cell_windows
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["ClusterParams", "ClusterResult", "EuclideanClusterExtraction", "euclidean_clusters"]


@dataclass(frozen=True)
class ClusterParams:
    """Parameters of :class:`EuclideanClusterExtraction` (PCL names).

    tolerance: neighbour distance in metres (PCL ``setClusterTolerance``), default 0.008.
    min_cluster_size: smallest kept cluster in points (PCL ``setMinClusterSize``), default 50.
    max_cluster_size: largest kept cluster in points (PCL ``setMaxClusterSize``), default unlimited.
    """

    tolerance: float = 0.008
    min_cluster_size: int = 50
    max_cluster_size: float = math.inf

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"clustering: tolerance must be a positive number of metres, got {self.tolerance}")
        if self.min_cluster_size < 1 or self.max_cluster_size < self.min_cluster_size:
            raise InputError("clustering: need 1 <= min_cluster_size <= max_cluster_size, got "
                             f"{self.min_cluster_size}, {self.max_cluster_size}")


@dataclass(frozen=True)
class ClusterResult:
    """labels (N,) int32 (0 = largest kept cluster, -1 = dropped or NaN); sizes (K,) int32,
    points per kept cluster, descending."""

    labels: np.ndarray
    sizes: np.ndarray

    @property
    def n_clusters(self) -> int:
        return len(self.sizes)

    def indices(self, label: int) -> np.ndarray:
        """Point indices of cluster ``label`` (PCL's ``PointIndices``)."""
        return np.nonzero(self.labels == label)[0]


# ----------------------------------------------------------------------------- kernels

@wp.kernel(enable_backward=False)
def _unions(g: GridView, cell_start: wp.array(dtype=wp.int32), tol2: float, win: wp.array(dtype=wp.int32),
            parent: wp.array(dtype=wp.int32), n: int, chunk: int):
    # Node k = sorted position; one cell after another, so the column windows are
    # found once per cell. Each pair is joined once, from its smaller end: of the 9
    # columns only the own column (positions after k) and the 4 columns with larger
    # keys, (0, +1) and (+1, *), can hold later positions: cell_windows from column 4.
    t = wp.tid()
    c, end = chunk_span(t, chunk, n)
    wb = t * 10
    while c < end:
        k0, k1 = cell_windows(g, cell_start, c, 4, win, wb)
        k = k0
        while k < k1:
            q = g.pos[k]
            o = int(0)
            while o < 5:
                m = win[wb + 2 * o]
                e = win[wb + 2 * o + 1]
                if o == 0:
                    m = wp.max(m, k + 1)
                while m < e:
                    d = g.pos[m] - q
                    if wp.dot(d, d) < tol2:
                        uf_union(parent, k, m)
                    m += 1
                o += 1
            k += 1
        c += 1


class _Engine(ChunkedEngine):
    def __init__(self, device: str, parallel: bool | None = None):
        super().__init__(device, parallel)
        self.grid = CellGrid(device, self.parallel, "points")
        self.cache = self.grid.cache

    def run(self, points: Any, prm: ClusterParams) -> ClusterResult:
        c = self.cache
        p_d = to_device(c, "points", as_points(points), wp.vec3)
        n_all = int(p_d.shape[0])
        labels = c.full("labels", n_all, wp.int32, -1)
        g = self.grid.build(p_d, prm.tolerance)
        n = g.n
        if n == 0:
            return ClusterResult(to_host(labels, n_all), np.zeros(0, np.int32))
        parent = c.get("parent", n, wp.int32)
        wp.copy(parent, iota(c, n))
        tol = np.float32(prm.tolerance)
        starts, n_cells = g.cells()
        chunk = chunk_size("cuda" if self.parallel else self.device, n_cells)
        threads = (n_cells + chunk - 1) // chunk
        win = c.get("windows", 10 * threads, wp.int32)
        wp.launch(_unions, dim=threads, device=self.device,
                  inputs=[g.view, starts, float(tol * tol), win, parent, n_cells, chunk])
        sizes = rank_components(c, self._launch, parent, g.view.idx, n, n_all, int(prm.min_cluster_size),
                                prm.max_cluster_size, labels, host=self.device == "cpu" and not self.parallel)
        return ClusterResult(to_host(labels, n_all), sizes)


_ENGINES = ThreadEngines()  # per device and thread


# ----------------------------------------------------------------------------- public API

class EuclideanClusterExtraction:
    """``EuclideanClusterExtraction(params, device)(points (N, 3)) -> ClusterResult``."""

    def __init__(self, params: ClusterParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or ClusterParams()
        self.device = resolve_device(device)
        self._engine = _Engine(self.device, _parallel)

    def __call__(self, points: Any) -> ClusterResult:
        return self._engine.run(points, self.params)


def euclidean_clusters(points: Any, params: ClusterParams | None = None, device: str | None = None
                       ) -> ClusterResult:
    """One-shot :class:`EuclideanClusterExtraction` (buffers shared per device and thread)."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _Engine(dev)
    return eng.run(points, params or ClusterParams())
