"""A sorted cell grid over a point set: the neighbour structure of the radius
search, the nearest-neighbour search and the Euclidean clustering.

Points are binned into cubic cells of edge ``h`` (at least the search radius),
cell coordinates ``floor(p / h) - k_min`` packed into one 64-bit key
``(x << (b_y + b_z)) | (y << b_z) | z`` with only as many bits per axis as the
extent needs. The points are radix-sorted by key, so each *column* of cells
``(x, y, *)`` is one contiguous, z-ordered slice. A query for the 3 x 3 x 3
cells around ``q`` visits 9 columns, binary-searches the first key of the
z-range ``[z - 1, z + 1]`` and walks the slice: the camera looks along z, so a
surface crosses few cells of a column and the walk is short.

Columns are found in a dense table indexed by ``(x << b_y) | y`` when it is
small (at most ``4 n`` entries), otherwise in an open-addressing hash table, so
no extent (a stray point kilometres away) costs memory. Axes needing more than
20 bits coarsen ``h`` (still correct, only slower).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from weldseam.kernels._arrays import ChunkedEngine
from weldseam.kernels._compact import flagged_positions, inclusive_scan
from weldseam.kernels._funcs import FLT_MAX, cell_coord, chunk_span, finite3
from weldseam.kernels._sort import bit_width, sort_pairs
from weldseam.kernels.device import warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

MAX_AXIS_BITS = 20


@wp.struct
class GridView:
    pos: wp.array(dtype=wp.vec3)       # finite points, sorted by cell key
    idx: wp.array(dtype=wp.int32)      # their original indices
    key: wp.array(dtype=wp.int64)      # their cell keys (ascending)
    col_start: wp.array(dtype=wp.int32)
    col_end: wp.array(dtype=wp.int32)
    tkey: wp.array(dtype=wp.int64)     # hash table of column ids (-1 = empty); unused when dense
    inv: wp.float64                    # 1 / h
    lx: wp.int64
    ly: wp.int64
    lz: wp.int64
    sx: wp.int64
    sy: wp.int64
    by: wp.int64
    xmax: wp.int64
    ymax: wp.int64
    zmax: wp.int64
    dense: int
    tmask: wp.int64
    n: int
    label_stride: wp.int64             # x cells between two labels' blocks (build_labelled); 0 otherwise


@wp.kernel(enable_backward=False)
def extent_kernel(points: wp.array(dtype=wp.vec3), lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3),
                  count: wp.array(dtype=wp.int32), n: int, chunk: int):
    """Bounding box and number of the finite points."""
    i, end = chunk_span(wp.tid(), chunk, n)
    a = wp.vec3(FLT_MAX, FLT_MAX, FLT_MAX)
    b = wp.vec3(-FLT_MAX, -FLT_MAX, -FLT_MAX)
    c = int(0)
    while i < end:
        p = points[i]
        if finite3(p):
            a = wp.min(a, p)
            b = wp.max(b, p)
            c += 1
        i += 1
    if c > 0:
        wp.atomic_min(lo, 0, a)
        wp.atomic_max(hi, 0, b)
        wp.atomic_add(count, 0, c)


@wp.kernel(enable_backward=False)
def _pack_box(lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32),
              box: wp.array(dtype=wp.float64)):
    # One array for the host to read: one synchronisation instead of three on a GPU.
    for k in range(3):
        box[k] = wp.float64(lo[0][k])
        box[3 + k] = wp.float64(hi[0][k])
    box[6] = wp.float64(count[0])


@wp.kernel(enable_backward=False)
def _empty_box(lo: wp.array(dtype=wp.vec3), hi: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32)):
    # One launch instead of three fills (each a launch's worth of host work on the CPU).
    lo[0] = wp.vec3(FLT_MAX, FLT_MAX, FLT_MAX)
    hi[0] = wp.vec3(-FLT_MAX, -FLT_MAX, -FLT_MAX)
    count[0] = 0


def bounding_box(engine: ChunkedEngine, points: Any, n: int, gpu_chunk: int = 256
                 ) -> tuple[np.ndarray, np.ndarray, int]:
    """``(lo (3,), hi (3,), count)`` of the finite ones among the first ``n`` points (a
    ``wp.array`` of vec3 on ``engine``'s device), float64; zeros and 0 when none is finite."""
    c = engine.cache
    lo = c.get("box.lo", 1, wp.vec3)
    hi = c.get("box.hi", 1, wp.vec3)
    cnt = c.get("box.count", 1, wp.int32)
    engine._launch_single(_empty_box, [lo, hi, cnt])
    engine._launch(extent_kernel, n, [points, lo, hi, cnt], gpu_chunk=gpu_chunk)
    box = c.get("box", 7, wp.float64)
    engine._launch_single(_pack_box, [lo, hi, cnt, box])
    v = box.numpy()
    count = int(v[6])
    if count == 0:
        return np.zeros(3), np.zeros(3), 0
    return v[0:3].copy(), v[3:6].copy(), count


@wp.kernel(enable_backward=False)
def _cell_keys(points: wp.array(dtype=wp.vec3), inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64,
               sx: wp.int64, sy: wp.int64, key: wp.array(dtype=wp.int64), val: wp.array(dtype=wp.int32),
               n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        p = points[i]
        k = wp.int64(-1)  # NaN points: all key bits set, sorted behind every cell
        if finite3(p):
            k = (((cell_coord(p[0], inv) - lx) << sx) | ((cell_coord(p[1], inv) - ly) << sy)
                 | (cell_coord(p[2], inv) - lz))
        key[i] = k
        val[i] = i
        i += 1


@wp.kernel(enable_backward=False)
def _labelled_cell_keys(points: wp.array(dtype=wp.vec3), labels: wp.array(dtype=wp.int32), k_labels: int,
                        inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64, stride: wp.int64, sx: wp.int64,
                        sy: wp.int64, key: wp.array(dtype=wp.int64), val: wp.array(dtype=wp.int32), n: int,
                        chunk: int):
    # _cell_keys with label l's cells moved l * stride columns along x (see build_labelled).
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        p = points[i]
        lab = labels[i]
        k = wp.int64(-1)  # NaN or unlabelled points: sorted behind every cell
        if finite3(p) and lab >= 0 and lab < k_labels:
            k = (((cell_coord(p[0], inv) - lx + wp.int64(lab) * stride) << sx)
                 | ((cell_coord(p[1], inv) - ly) << sy) | (cell_coord(p[2], inv) - lz))
        key[i] = k
        val[i] = i
        i += 1


# (A chunked kernel: its head and loop are every chunked kernel's, see _funcs.chunk_span;
# a Warp kernel cannot take its body as an argument.)
@wp.kernel(enable_backward=False)
def _gather_sorted(points: wp.array(dtype=wp.vec3), val: wp.array(dtype=wp.int32), pos: wp.array(dtype=wp.vec3),
                   n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        pos[i] = points[val[i]]
        i += 1


@wp.func
def hash_slot(col: wp.int64, mask: wp.int64) -> wp.int64:
    h = wp.uint64(col) * wp.uint64(6384245875588680493)
    return wp.int64(h >> wp.uint64(29)) & mask


@wp.kernel(enable_backward=False)
def _columns(key: wp.array(dtype=wp.int64), sy: wp.int64, dense: int, col_start: wp.array(dtype=wp.int32),
             col_end: wp.array(dtype=wp.int32), tkey: wp.array(dtype=wp.int64), tmask: wp.int64, n: int,
             chunk: int):
    # Every sorted position that starts a column records the column's slice.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        col = key[i] >> sy
        if i == 0 or (key[i - 1] >> sy) != col:
            j = i + 1
            while j < n:
                if (key[j] >> sy) != col:
                    break
                j += 1
            slot = col
            if dense == 0:
                slot = hash_slot(col, tmask)
                while wp.atomic_cas(tkey, int(slot), wp.int64(-1), col) != wp.int64(-1):
                    slot = (slot + wp.int64(1)) & tmask
            col_start[int(slot)] = i
            col_end[int(slot)] = j
        i += 1


@wp.func
def column_slot(g: GridView, cx: wp.int64, cy: wp.int64) -> int:
    """Slot of column (cx, cy) in ``col_start``/``col_end``, -1 if outside or empty."""
    if cx < wp.int64(0) or cy < wp.int64(0) or cx > g.xmax or cy > g.ymax:
        return -1
    col = (cx << g.by) | cy
    if g.dense == 1:
        return int(col)
    slot = hash_slot(col, g.tmask)
    while True:
        k = g.tkey[int(slot)]
        if k == col:
            return int(slot)
        if k == wp.int64(-1):
            return -1
        slot = (slot + wp.int64(1)) & g.tmask
    return -1


@wp.func
def lower_bound(key: wp.array(dtype=wp.int64), a: int, b: int, value: wp.int64) -> int:
    lo = a
    hi = b
    while lo < hi:
        mid = (lo + hi) >> 1
        if key[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@wp.func
def query_cell(g: GridView, q: wp.vec3) -> wp.vec3l:
    return wp.vec3l(cell_coord(q[0], g.inv) - g.lx, cell_coord(q[1], g.inv) - g.ly, cell_coord(q[2], g.inv) - g.lz)


@wp.func
def query_cell_of(g: GridView, q: wp.vec3, label: int) -> wp.vec3l:
    """The cell of ``q`` among the points of ``label`` in a grid from ``CellGrid.build_labelled``."""
    c = query_cell(g, q)
    return wp.vec3l(c[0] + wp.int64(label) * g.label_stride, c[1], c[2])


@wp.func
def column_window(g: GridView, cx: wp.int64, cy: wp.int64, cz: wp.int64) -> wp.vec2i:
    """Sorted positions ``[a, b)`` of the cells (cx, cy, cz-1 .. cz+1)."""
    slot = column_slot(g, cx, cy)
    if slot < 0:
        return wp.vec2i(0, 0)
    a = g.col_start[slot]
    b = g.col_end[slot]
    z0 = wp.max(cz - wp.int64(1), wp.int64(0))
    z1 = wp.min(cz + wp.int64(1), g.zmax)
    if z0 > z1:
        return wp.vec2i(0, 0)
    base = (cx << g.sx) | (cy << g.sy)
    lo = base | z0
    hi = (base | z1) + wp.int64(1)  # exclusive bound; z1 + 1 may not fit the z bits
    if b - a <= 24:
        # Short column (the usual case): a linear walk beats two binary searches.
        while a < b and g.key[a] < lo:
            a += 1
        e = a
        while e < b and g.key[e] < hi:
            e += 1
        return wp.vec2i(a, e)
    s = lower_bound(g.key, a, b, lo)
    return wp.vec2i(s, lower_bound(g.key, s, b, hi))


@wp.kernel(enable_backward=False)
def _cell_flags(key: wp.array(dtype=wp.int64), flag: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        f = 0
        if i == 0 or key[i] != key[i - 1]:
            f = 1
        flag[i] = f
        i += 1


@wp.func
def cell_of_key(g: GridView, key: wp.int64) -> wp.vec3l:
    """Cell coordinates (relative to the grid's origin) of a packed key."""
    zmask = (wp.int64(1) << g.sy) - wp.int64(1)
    ymask = (wp.int64(1) << g.by) - wp.int64(1)
    return wp.vec3l(key >> g.sx, (key >> g.sy) & ymask, key & zmask)


@wp.func
def cell_windows(g: GridView, cell_start: wp.array(dtype=wp.int32), c: int, first_column: int,
                 win: wp.array(dtype=wp.int32), wb: int):
    """``(k0, k1)``, the sorted positions of occupied cell ``c`` (``cells()``), after storing
    into ``win[wb:]`` the ``column_window`` pairs of the columns ``j = first_column .. 8``
    around it, ``j = 3 (dx + 1) + (dy + 1)``: from 0 all nine; from 4 the cell's own
    column and the four with larger keys, (0, +1) and (+1, *). A walk over the cells
    finds these windows once per cell instead of once per point."""
    k0 = cell_start[c]
    k1 = cell_start[c + 1]
    cc = cell_of_key(g, g.key[k0])
    j = first_column
    while j < 9:
        w = column_window(g, cc[0] + wp.int64(j / 3 - 1), cc[1] + wp.int64(j % 3 - 1), cc[2])
        o = wb + 2 * (j - first_column)
        win[o] = w[0]
        win[o + 1] = w[1]
        j += 1
    return k0, k1


class CellGrid(ChunkedEngine):
    """Device-side grid over a point set; ``build(points, h)`` then pass ``view`` to kernels."""

    def __init__(self, device: str, parallel: bool | None = None, prefix: str = "grid"):
        super().__init__(device, parallel)
        self.prefix = prefix
        self.view = GridView()
        self.n = 0
        self.h = 0.0

    def build(self, points: Any, h: float) -> "CellGrid":
        """Bin ``points`` (wp.array of vec3 on this device, NaN allowed) into cells of edge ``>= h``."""
        n = int(points.shape[0])
        lo_h, hi_h, n_valid = bounding_box(self, points, n)
        return self._bin(points, n, lo_h, hi_h, n_valid, h, None, 1, 0)

    def build_labelled(self, points: Any, labels: Any, n_labels: int, n_labelled: int, h: float) -> "CellGrid":
        """One grid holding a separate grid of each label's points (``labels`` a wp.array of int32,
        ``0 .. n_labels-1``; others and NaN points are left out; ``n_labelled`` of them are in).

        Label ``l``'s cells sit ``l * label_stride`` columns along x, two empty columns apart from
        the next label's, so a walk of the 3 x 3 x 3 cells around ``query_cell_of(g, q, l)`` meets
        the points of label ``l`` only: one bounding box, one sort and one column table for all the
        labels, where a grid per label took ``n_labels`` of each."""
        n = int(points.shape[0])
        lo_h, hi_h, _ = bounding_box(self, points, n)
        return self._bin(points, n, lo_h, hi_h, int(n_labelled), h, labels, max(1, int(n_labels)), 2)

    def _bin(self, points: Any, n: int, lo_h: np.ndarray, hi_h: np.ndarray, n_valid: int, h: float,
             labels: Any, n_labels: int, spacer: int) -> "CellGrid":
        c = self.cache
        span = float(np.max(hi_h - lo_h))
        # (Labelled: the labels' blocks widen x, so every axis gets fewer bits: the key stays in 63.)
        axis_bits = MAX_AXIS_BITS - (bit_width(n_labels) if labels is not None else 0)
        h = max(float(h), span / float(1 << axis_bits), 1e-30)
        inv = 1.0 / h
        kmin = np.floor(lo_h * inv).astype(np.int64)
        kmax = np.floor(hi_h * inv).astype(np.int64) - kmin
        stride = int(kmax[0]) + 1 + spacer if labels is not None else 0
        if labels is not None:
            kmax[0] = (n_labels - 1) * stride + int(kmax[0])
        bits = [bit_width(int(v)) for v in kmax]
        sy, sx = bits[2], bits[1] + bits[2]
        n_cols = ((int(kmax[0]) + 1) << bits[1])
        dense = n_cols <= max(4 * n_valid, 1 << 12)

        key = c.get(self.prefix + ".key", 2 * max(n, 1), wp.int64)
        val = c.get(self.prefix + ".val", 2 * max(n, 1), wp.int32)
        origin = [wp.int64(int(v)) for v in kmin]
        if labels is None:
            self._launch(_cell_keys, n, [points, wp.float64(inv), *origin, wp.int64(sx), wp.int64(sy), key, val])
        else:
            self._launch(_labelled_cell_keys, n, [points, labels, int(n_labels), wp.float64(inv), *origin,
                                                  wp.int64(stride), wp.int64(sx), wp.int64(sy), key, val])
        sort_pairs(c, key, val, n, sum(bits) + 1)
        pos = c.get(self.prefix + ".pos", max(n_valid, 1), wp.vec3)
        self._launch(_gather_sorted, n_valid, [points, val, pos])
        if dense:
            size, tmask = n_cols, 0
            tkey = c.get(self.prefix + ".tkey_dummy", 1, wp.int64)
        else:
            size = 1 << max(4, (2 * n_valid).bit_length())
            tmask = size - 1
            tkey = c.full(self.prefix + ".tkey", size, wp.int64, -1)
        col_start = c.zeros(self.prefix + ".col_start", size, wp.int32)
        col_end = c.zeros(self.prefix + ".col_end", size, wp.int32)
        self._launch(_columns, n_valid, [key, wp.int64(sy), int(dense), col_start, col_end, tkey, wp.int64(tmask)])

        v = self.view
        v.pos, v.idx, v.key = pos, val, key
        v.col_start, v.col_end, v.tkey = col_start, col_end, tkey
        v.inv = wp.float64(inv)
        v.lx, v.ly, v.lz = origin
        v.sx, v.sy, v.by = wp.int64(sx), wp.int64(sy), wp.int64(bits[1])
        v.xmax, v.ymax, v.zmax = (wp.int64(int(x)) for x in kmax)
        v.dense = int(dense)
        v.tmask = wp.int64(tmask)
        v.n = n_valid
        v.label_stride = wp.int64(stride)
        self.n, self.h = n_valid, h
        self.n_cells = 0
        return self

    def cells(self) -> tuple[Any, int]:
        """``(cell_start, n_cells)``: sorted positions where each occupied cell starts, plus ``n``."""
        c, n = self.cache, self.n
        if n == 0:
            return c.get(self.prefix + ".cell_start", 1, wp.int32), 0
        flag = c.get(self.prefix + ".cflag", n, wp.int32)
        self._launch(_cell_flags, n, [self.view.key, flag])
        incl, total = inclusive_scan(c, self.prefix + ".cincl", flag, n)
        starts = c.get(self.prefix + ".cell_start", total + 1, wp.int32)
        self._launch(flagged_positions, n, [flag, incl, starts])  # and n, where the last cell ends
        self.n_cells = total
        return starts, total
