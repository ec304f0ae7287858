"""Small ``@wp.func`` helpers shared by the kernel modules.

Notes on Warp's CPU backend that shaped them (measured on the 2-core dev box):
``wp.isfinite`` costs ~6 ns per call there, ``|x| <= FLT_MAX`` (false for NaN
and inf) well under one; ``for i in range(n)`` loops cost ~4x a ``while``
loop; and two variables assigned from one expression (``a, b = x, x``) alias
each other inside loops, so loop-carried values get their own constructors.
"""

from __future__ import annotations

from weldseam.kernels.device import warp

wp = warp()

FLT_MAX = 3.4028234663852886e38


@wp.func
def chunk_span(t: int, chunk: int, n: int):
    """``[start, end)``: the elements that thread ``t`` of a chunked launch handles
    (``ChunkedEngine._launch``: ``chunk = n`` on the CPU's one thread, a few on CUDA).

    Every chunked kernel still opens alike (decorator, a signature ending in ``n: int,
    chunk: int``, this call, ``while i < end``) and ends with ``i += 1``: a Warp kernel
    cannot take its per-element body as a function argument, and a ``for`` over the
    span runs several times slower than the ``while`` on the CPU backend."""
    start = t * chunk
    return start, wp.min(n, start + chunk)


@wp.func
def finite1(x: float) -> bool:
    return wp.abs(x) <= 3.4028234663852886e38


@wp.func
def finite3(p: wp.vec3) -> bool:
    return (wp.abs(p[0]) <= 3.4028234663852886e38 and wp.abs(p[1]) <= 3.4028234663852886e38
            and wp.abs(p[2]) <= 3.4028234663852886e38)


@wp.func
def unmasked(mask: wp.array(dtype=wp.uint8), use_mask: int, i: int) -> bool:
    """Element ``i`` passes an optional mask: none is in use, or ``mask[i]`` is set.
    (Warp's ``and``/``or`` evaluate both sides, so an unused mask, a one-element
    placeholder, is only read behind this ``if``.)"""
    if use_mask == 0:
        return True
    return mask[i] != wp.uint8(0)


@wp.func
def cell_coord(v: float, inv: wp.float64) -> wp.int64:
    """``floor(v * inv)`` in float64, as a 64-bit integer (voxel and grid cell coordinates)."""
    return wp.int64(wp.floor(wp.float64(v) * inv))


@wp.func
def uf_find(parent: wp.array(dtype=wp.int32), x: int) -> int:
    """Root of ``x`` (roots are their own parent), halving the path on the way:
    each visited node is re-pointed at its grandparent. Concurrent halving is
    benign, it only ever points a node at one of its ancestors."""
    p = parent[x]
    while p != x:
        gp = parent[p]
        parent[x] = gp
        x = p
        p = gp
    return x


@wp.func
def uf_root(parent: wp.array(dtype=wp.int32), x: int) -> int:
    """Root of ``x`` without writing: safe while other threads read the forest."""
    p = parent[x]
    while p != x:
        x = p
        p = parent[x]
    return x


@wp.func
def uf_union(parent: wp.array(dtype=wp.int32), a: int, b: int):
    """Join the sets of ``a`` and ``b``: the larger root is hooked onto the smaller
    with a compare-and-swap, so concurrent unions never lose an edge and every
    root is the smallest element of its set."""
    while True:
        ra = uf_find(parent, a)
        rb = uf_find(parent, b)
        if ra == rb:
            return
        lo = wp.min(ra, rb)
        hi = wp.max(ra, rb)
        if wp.atomic_cas(parent, hi, hi, lo) == hi:
            return
        a = lo
        b = hi


@wp.func
def forward_step(k: int):
    """``(dy, dx)`` of the ``k``-th of an image's four forward neighbour directions (0-3: right,
    down, down-right, down-left): with their opposites, every pair of opposite neighbours once."""
    dy = int(0)
    dx = int(1)
    if k == 1:
        dy = 1
        dx = 0
    elif k == 2:
        dy = 1
        dx = 1
    elif k == 3:
        dy = 1
        dx = -1
    return dy, dx
