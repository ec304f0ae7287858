"""Euclidean minimum spanning tree of a small point set: Prim's algorithm on the complete graph.

For ``m`` nodes ``p_i`` the tree joins them all with the least total edge length
``sum |p_i - p_parent(i)|``. Prim grows it from node 0: each step adds the node outside
the tree nearest to it (the first such node where two are equally near) and lowers
the keys ``d_j = min(d_j, |p_j - p_k|^2)`` of the rest against the node ``k`` just added.
That is ``m`` steps of ``O(m)`` work, with no storage beyond the keys: the distances are
recomputed, never tabulated (a table of ``m^2`` doubles is 32 MB at ``m = 2000``).

The weld path's first guess is the longest branch of this tree over the voxel-thinned
centre samples (``seam._path.backbone``): a few hundred nodes, at most about 2000.
The steps depend on each other, so the kernel runs on one thread: on the CPU that is
the compiled loop instead of ``m`` rounds of NumPy calls (~20 us each); on CUDA it
saves the ``m`` launches a parallel argmin per step would need, but one GPU thread runs
the ``m^2`` steps at memory latency: well under a millisecond for the usual few hundred
nodes, tens of milliseconds at the 2000-node cap (not timed on a GPU yet; one block
sharing the keys and reducing the argmin per step is the way to go there).

Float64 throughout: on coincident or equally spaced samples a float32 key decides
ties differently from one platform to another.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, to_device, to_host
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})

__all__ = ["SpanningTree", "minimum_spanning_tree"]


@wp.kernel(enable_backward=False)
def _prim(nodes: wp.array(dtype=wp.vec3d), m: int, key: wp.array(dtype=wp.float64),
          in_tree: wp.array(dtype=wp.int32), parent: wp.array(dtype=wp.int32), length: wp.array(dtype=wp.float64)):
    inf = wp.float64(1.0e300)
    j = int(0)
    while j < m:
        key[j] = inf
        in_tree[j] = 0
        parent[j] = -1
        j += 1
    key[0] = wp.float64(0.0)
    step = int(0)
    while step < m:
        k = int(-1)
        best = wp.float64(1.0e300)
        j = int(0)
        while j < m:
            if in_tree[j] == 0 and (k < 0 or key[j] < best):
                k = j
                best = key[j]
            j += 1
        in_tree[k] = 1
        length[k] = wp.sqrt(key[k])
        pk = nodes[k]
        j = int(0)
        while j < m:
            if in_tree[j] == 0:
                d = nodes[j] - pk
                d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                if d2 < key[j]:
                    key[j] = d2
                    parent[j] = k
            j += 1
        step += 1


class SpanningTree(ChunkedEngine):
    """``SpanningTree(device)(nodes (m, 3)) -> (parent (m,) int64, length (m,) float64)``.

    ``parent[0] = -1`` (the root), ``length[i] = |p_i - p_parent(i)|`` (0 at the root)."""

    def __init__(self, device: str | None = None):
        super().__init__(resolve_device(device))

    def __call__(self, nodes: Any) -> tuple[np.ndarray, np.ndarray]:
        pts = np.ascontiguousarray(np.asarray(nodes, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"spanning tree: nodes must be m x 3, got shape {pts.shape}")
        m = len(pts)
        if m == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        if not np.isfinite(pts).all():
            raise InputError("spanning tree: nodes must be finite")
        c = self.cache
        nodes_d = to_device(c, "nodes", pts, wp.vec3d)
        key = c.get("key", m, wp.float64)
        in_tree = c.get("in_tree", m, wp.int32)
        parent = c.get("parent", m, wp.int32)
        length = c.get("length", m, wp.float64)
        self._launch_single(_prim, [nodes_d, m, key, in_tree, parent, length])
        return to_host(parent, m).astype(np.int64), to_host(length, m)


_ENGINES = ThreadEngines()  # per device and thread


def minimum_spanning_tree(nodes: Any, device: str | None = "cpu") -> tuple[np.ndarray, np.ndarray]:
    """Parent (m,) and edge length (m,) of the Euclidean minimum spanning tree of ``nodes (m, 3)``."""
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = SpanningTree(dev)
    return eng(nodes)
