"""Ranking of union-find components, shared by :mod:`~weldseam.kernels.clustering`
and :mod:`~weldseam.kernels.organized_components`.

After the unions every node jumps to its root; components are counted, those
inside the size limits are sorted by (size descending, lowest original index)
and numbered 0, 1, ...; each node's label is its component's rank.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from weldseam.kernels._arrays import BufferCache, to_host
from weldseam.kernels._compact import inclusive_scan
from weldseam.kernels._funcs import chunk_span, uf_root, unmasked
from weldseam.kernels._sort import bit_width, sort_pairs
from weldseam.kernels.device import warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile


@wp.kernel(enable_backward=False)
def _roots(parent: wp.array(dtype=wp.int32), idx: wp.array(dtype=wp.int32), size: wp.array(dtype=wp.int32),
           minidx: wp.array(dtype=wp.int32), root: wp.array(dtype=wp.int32), n: int, chunk: int):
    # Read-only finds into a separate array: a path-halving find here would race with
    # another thread's final write of a node's root (seen on an H100 as wrong labels).
    k, end = chunk_span(wp.tid(), chunk, n)
    while k < end:
        r = uf_root(parent, k)
        root[k] = r
        wp.atomic_add(size, r, 1)
        wp.atomic_min(minidx, r, idx[k])
        k += 1


@wp.kernel(enable_backward=False)
def _select(parent: wp.array(dtype=wp.int32), size: wp.array(dtype=wp.int32), min_size: int, max_size: int,
            valid: wp.array(dtype=wp.uint8), use_valid: int, flag: wp.array(dtype=wp.int32), n: int, chunk: int):
    k, end = chunk_span(wp.tid(), chunk, n)
    while k < end:
        f = 0
        if parent[k] == k and size[k] >= min_size and size[k] <= max_size and unmasked(valid, use_valid, k):
            f = 1
        flag[k] = f
        k += 1


@wp.kernel(enable_backward=False)
def _compact(flag: wp.array(dtype=wp.int32), incl: wp.array(dtype=wp.int32), size: wp.array(dtype=wp.int32),
             minidx: wp.array(dtype=wp.int32), total: int, bw: int, key: wp.array(dtype=wp.int64),
             val: wp.array(dtype=wp.int32), n: int, chunk: int):
    # Sort key: larger clusters first, then the cluster holding the lowest point index.
    k, end = chunk_span(wp.tid(), chunk, n)
    while k < end:
        if flag[k] == 1:
            c = incl[k] - 1
            key[c] = (wp.int64(total - size[k]) << wp.int64(bw)) | wp.int64(minidx[k])
            val[c] = k
        k += 1


# (A chunked kernel: its head and loop are every chunked kernel's, see _funcs.chunk_span;
# a Warp kernel cannot take its body as an argument.)
@wp.kernel(enable_backward=False)
def _ranks(val: wp.array(dtype=wp.int32), size: wp.array(dtype=wp.int32), rank_of: wp.array(dtype=wp.int32),
           sizes: wp.array(dtype=wp.int32), n: int, chunk: int):
    c, end = chunk_span(wp.tid(), chunk, n)
    while c < end:
        rank_of[val[c]] = c
        sizes[c] = size[val[c]]
        c += 1


@wp.kernel(enable_backward=False)
def _labels(root: wp.array(dtype=wp.int32), idx: wp.array(dtype=wp.int32), rank_of: wp.array(dtype=wp.int32),
            labels: wp.array(dtype=wp.int32), n: int, chunk: int):
    k, end = chunk_span(wp.tid(), chunk, n)
    while k < end:
        labels[idx[k]] = rank_of[root[k]]
        k += 1


def iota(cache: BufferCache, n: int) -> Any:
    """Cached device array ``0, 1, ..., n-1`` (int32)."""
    arr = cache.get("iota", n, wp.int32)
    if cache._views.get(("iota.filled", n)) is not arr:
        arr.assign(np.arange(n, dtype=np.int32))
        cache._views[("iota.filled", n)] = arr
    return arr


def rank_components(cache: BufferCache, launch: Callable, parent: Any, idx: Any, n: int, n_total: int,
                    min_size: int, max_size: float, labels: Any, valid: Any = None, host: bool = False,
                    identity: bool = False) -> np.ndarray:
    """Write ranked labels into ``labels`` (indexed by ``idx[node]``, pre-filled with -1); return the sizes.

    ``launch(kernel, n, inputs)`` runs a chunked kernel; ``n_total`` bounds the original indices;
    nodes with ``valid[node] == 0`` (uint8, optional) are never a component.
    ``host`` (the CPU device's serial plan only, where device arrays are host memory): after
    the roots, select, sort and label in NumPy (the same ranks, one launch instead of ten:
    a scan's virtual views label 17-37 small images each). ``identity``: ``idx`` is
    ``0 .. n-1`` (an organized image's pixels), so the labels are written in order.
    """
    c = cache
    size = c.zeros("cc.size", n, wp.int32)
    minidx = c.full("cc.minidx", n, wp.int32, np.iinfo(np.int32).max)
    root = c.get("cc.root", n, wp.int32)
    launch(_roots, n, [parent, idx, size, minidx, root])
    if host:
        return _rank_on_host(parent.numpy()[:n], idx.numpy()[:n], size.numpy(), minidx.numpy(), root.numpy(),
                             min_size, max_size, labels.numpy(), None if valid is None else valid.numpy()[:n],
                             identity)
    flag = c.get("cc.flag", n, wp.int32)
    use_valid = valid is not None
    if valid is None:
        valid = c.get("cc.valid_dummy", 1, wp.uint8)
    launch(_select, n, [parent, size, int(min_size), int(min(max_size, np.iinfo(np.int32).max)), valid,
                        int(use_valid), flag])
    incl, k = inclusive_scan(c, "cc.incl", flag, n)
    if k == 0:
        return np.zeros(0, np.int32)
    bw = bit_width(n_total)
    key = c.get("cc.key", 2 * k, wp.int64)
    val = c.get("cc.val", 2 * k, wp.int32)
    launch(_compact, n, [flag, incl, size, minidx, n_total, bw, key, val])
    sort_pairs(c, key, val, k, 2 * bw + 1)
    rank_of = c.full("cc.rank_of", n, wp.int32, -1)
    sizes = c.get("cc.sizes", k, wp.int32)
    launch(_ranks, k, [val, size, rank_of, sizes])
    launch(_labels, n, [root, idx, rank_of, labels])
    return to_host(sizes, k)


def _rank_on_host(parent: np.ndarray, idx: np.ndarray, size: np.ndarray, minidx: np.ndarray, root: np.ndarray,
                  min_size: int, max_size: float, labels: np.ndarray, valid: np.ndarray | None,
                  identity: bool = False) -> np.ndarray:
    """:func:`rank_components` after ``_roots``, in NumPy on views of the CPU device's arrays: roots
    inside the size limits (and valid), ranked by (size descending, lowest original index), as the
    kernels' sort key orders them (the keys are unique: no tie to break)."""
    n = len(parent)
    flag = (parent == (idx if identity else np.arange(n, dtype=parent.dtype))) & (size >= min_size)
    flag &= size <= int(min(max_size, np.iinfo(np.int32).max))
    if valid is not None:
        flag &= valid != 0
    comps = np.flatnonzero(flag)
    if len(comps) == 0:
        return np.zeros(0, np.int32)
    ranked = comps[np.lexsort((minidx[comps], -size[comps].astype(np.int64)))]
    rank_of = np.full(n, -1, dtype=np.int32)
    rank_of[ranked] = np.arange(len(ranked), dtype=np.int32)
    if identity:
        np.take(rank_of, root, out=labels[:n])  # (a scattered store through idx costs ~3x the gather)
    else:
        labels[idx] = rank_of[root]
    return size[ranked].astype(np.int32)
