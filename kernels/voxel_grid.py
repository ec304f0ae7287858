"""Voxel-grid downsampling to per-voxel centroids (PCL's ``pcl::VoxelGrid``).

Every finite point ``p`` falls into the voxel ``k = floor(p / leaf_size)`` (per
axis, 64-bit integers); each occupied voxel with at least
``min_points_per_voxel`` points becomes the centroid of its points

    c_k = (1 / n_k) * sum_{p in voxel k} p      (float64 sums).

Algorithm (all on the device):

1. the per-axis minimum and maximum of ``k`` give the key width: ``k - k_min``
   packs into one 64-bit key with just as many bits per axis as the cloud's
   extent needs (a 2 m scene at 5 mm: 9 bits per axis);
2. consecutive input points with the same key form *runs* (an organized cloud
   in pixel order has 2-4 pixels per voxel per row), found with a prefix sum;
   every run sums its points;
3. runs are sorted by key (stable radix sort) and runs with equal keys are
   merged into voxels: on CUDA with a prefix sum; on the CPU by numbering the
   voxels along the sorted keys and adding the runs into them in input order
   (the same float64 sums: a voxel's runs stay in input order in a stable sort).

Voxel indices never overflow, unlike PCL's ("Leaf size is too small for the
input dataset. Integer indices would overflow", which one stray point
kilometres away triggers at millimetre leaves): keys only need
``sum_axis ceil(log2(extent / leaf))`` bits; beyond 63 bits (say 1e6 m extents
at 0.1 mm leaves) the runs are sorted axis by axis instead. Output voxels are
in ascending ``(kx, ky, kz)`` order, independent of the input order and the device.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_points, to_device, to_host
from weldseam.kernels._compact import inclusive_scan
from weldseam.kernels._grid import bounding_box
from weldseam.kernels._funcs import cell_coord, chunk_span, finite3
from weldseam.kernels._sort import bit_width, sort_pairs
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["VoxelGridParams", "VoxelResult", "VoxelGrid", "voxel_downsample"]


_COORD_LIMIT = 2.0 ** 62  # |p / leaf| beyond this does not fit the 64-bit voxel coordinate


@dataclass(frozen=True)
class VoxelGridParams:
    """Parameters of :class:`VoxelGrid`.

    leaf_size: voxel edge length in metres (PCL ``setLeafSize``), default 0.005.
    min_points_per_voxel: voxels with fewer points are dropped
        (PCL ``setMinimumPointsNumberPerVoxel``), default 1.
    """

    leaf_size: float = 0.005
    min_points_per_voxel: int = 1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.leaf_size) and self.leaf_size > 0):
            raise InputError(f"voxel grid: leaf_size must be a positive number of metres, got {self.leaf_size}")
        if int(self.min_points_per_voxel) < 1:
            raise InputError(f"voxel grid: min_points_per_voxel must be >= 1, got {self.min_points_per_voxel}")


@dataclass(frozen=True)
class VoxelResult:
    """Output of :class:`VoxelGrid` (numpy arrays on the host).

    centroids: (M, 3) float32, the centroid of each kept voxel.
    counts: (M,) int32, points per kept voxel.
    point_to_voxel: (N,) int32, row of ``centroids`` for each input point;
        -1 for NaN/inf points and points of dropped voxels.
    voxel_keys: (M, 3) int64, integer voxel coordinates ``floor(c / leaf_size)``,
        ascending lexicographically.
    """

    centroids: np.ndarray
    counts: np.ndarray
    point_to_voxel: np.ndarray
    voxel_keys: np.ndarray

    def __len__(self) -> int:
        return len(self.centroids)


def inverse_leaf(leaf_size: float) -> float:
    """``1 / leaf`` in float64 of the float32 leaf: voxel ``k = floor(float64(p) * inverse_leaf)``."""
    return 1.0 / float(np.float32(leaf_size))


# ----------------------------------------------------------------------------- kernels
#
# Two launch plans share the per-element code: the CPU runs the sequential
# kernels (``*_seq``, one thread walking the data once), CUDA the parallel ones
# (flags, prefix sum, then one thread per run or voxel). Both produce the same
# arrays; the tests run both plans on the CPU.

@wp.func
def _pack(p: wp.vec3, inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64, sx: wp.int64,
          sy: wp.int64) -> wp.int64:
    return ((cell_coord(p[0], inv) - lx) << sx) | ((cell_coord(p[1], inv) - ly) << sy) | (cell_coord(p[2], inv) - lz)


@wp.func
def _point_key(p: wp.vec3, i: int, inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64, sx: wp.int64,
               sy: wp.int64, packed: bool) -> wp.int64:
    # -1 for NaN points; without a packed key (over 63 bits) every point is its own run.
    k = wp.int64(-1)
    if finite3(p):
        if packed:
            k = _pack(p, inv, lx, ly, lz, sx, sy)
        else:
            k = wp.int64(i)
    return k


@wp.kernel(enable_backward=False)
def _runs_seq(points: wp.array(dtype=wp.vec3), inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64,
              sx: wp.int64, sy: wp.int64, packed: bool, point_run: wp.array(dtype=wp.int32),
              run_key: wp.array(dtype=wp.int64), run_val: wp.array(dtype=wp.int32),
              run_first: wp.array(dtype=wp.int32), run_sum: wp.array(dtype=wp.vec3d),
              run_count: wp.array(dtype=wp.int32), n_runs: wp.array(dtype=wp.int32), n: int):
    # One pass: consecutive points with equal keys form a run; each run sums its points.
    r = int(-1)
    cur = wp.int64(-1)
    s = wp.vec3d()
    c = int(0)
    i = int(0)
    while i < n:
        p = points[i]
        k = _point_key(p, i, inv, lx, ly, lz, sx, sy, packed)
        if k >= wp.int64(0):
            if k != cur:
                if r >= 0:
                    run_sum[r] = s
                    run_count[r] = c
                r += 1
                cur = k
                s = wp.vec3d()
                c = 0
                run_key[r] = k
                run_val[r] = r
                run_first[r] = i
            s += wp.vec3d(p)
            c += 1
            point_run[i] = r
        else:
            cur = wp.int64(-1)
            point_run[i] = -1
        i += 1
    if r >= 0:
        run_sum[r] = s
        run_count[r] = c
    n_runs[0] = r + 1


@wp.kernel(enable_backward=False)
def _run_flags(points: wp.array(dtype=wp.vec3), inv: wp.float64, lx: wp.int64, ly: wp.int64, lz: wp.int64,
               sx: wp.int64, sy: wp.int64, packed: bool, pkey: wp.array(dtype=wp.int64),
               flag: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    prev = wp.int64(-1)
    if i > 0:
        prev = _point_key(points[i - 1], i - 1, inv, lx, ly, lz, sx, sy, packed)
    while i < end:
        k = _point_key(points[i], i, inv, lx, ly, lz, sx, sy, packed)
        pkey[i] = k
        f = 0
        if k >= wp.int64(0) and k != prev:
            f = 1
        flag[i] = f
        prev = k
        i += 1


# (A chunked kernel: its head and loop are every chunked kernel's, see _funcs.chunk_span;
# a Warp kernel cannot take its body as an argument.)
@wp.kernel(enable_backward=False)
def _runs_par(points: wp.array(dtype=wp.vec3), pkey: wp.array(dtype=wp.int64), flag: wp.array(dtype=wp.int32),
              incl: wp.array(dtype=wp.int32), point_run: wp.array(dtype=wp.int32),
              run_key: wp.array(dtype=wp.int64), run_val: wp.array(dtype=wp.int32),
              run_first: wp.array(dtype=wp.int32), run_sum: wp.array(dtype=wp.vec3d),
              run_count: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if pkey[i] < wp.int64(0):
            point_run[i] = -1
        elif flag[i] == 1:
            r = incl[i] - 1
            k = pkey[i]
            s = wp.vec3d()
            c = int(0)
            j = i
            while j < n:
                if pkey[j] != k:
                    break
                s += wp.vec3d(points[j])
                point_run[j] = r
                c += 1
                j += 1
            run_key[r] = k
            run_val[r] = r
            run_first[r] = i
            run_sum[r] = s
            run_count[r] = c
        i += 1


@wp.kernel(enable_backward=False)
def _axis_keys(points: wp.array(dtype=wp.vec3), inv: wp.float64, lo: wp.int64, axis: int,
               run_first: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32),
               key: wp.array(dtype=wp.int64), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        key[i] = cell_coord(points[run_first[order[i]]][axis], inv) - lo
        i += 1


@wp.func
def _same_voxel(points: wp.array(dtype=wp.vec3), inv: wp.float64, packed: bool, key: wp.array(dtype=wp.int64),
                run_first: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32), i: int, j: int) -> bool:
    if packed:
        return key[i] == key[j]
    a = points[run_first[order[i]]]
    b = points[run_first[order[j]]]
    return (cell_coord(a[0], inv) == cell_coord(b[0], inv) and cell_coord(a[1], inv) == cell_coord(b[1], inv)
            and cell_coord(a[2], inv) == cell_coord(b[2], inv))


@wp.func
def _voxel_key(points: wp.array(dtype=wp.vec3), inv: wp.float64, packed: bool, key: wp.int64, first: int,
               lx: wp.int64, ly: wp.int64, lz: wp.int64, sx: wp.int64, sy: wp.int64, axis: int) -> wp.int64:
    if packed:
        if axis == 0:
            return (key >> sx) + lx
        if axis == 1:
            return ((key >> sy) & ((wp.int64(1) << (sx - sy)) - wp.int64(1))) + ly
        return (key & ((wp.int64(1) << sy) - wp.int64(1))) + lz
    return cell_coord(points[first][axis], inv)


@wp.func
def _mean(s: wp.vec3d, c: int) -> wp.vec3:
    # Component-wise: Warp's vec3d / float64 -> vec3 is several times slower on the CPU.
    d = wp.float64(c)
    return wp.vec3(wp.float32(s[0] / d), wp.float32(s[1] / d), wp.float32(s[2] / d))


@wp.func
def _first_point(order: wp.array(dtype=wp.int32), run_first: wp.array(dtype=wp.int32), i: int, j: int) -> int:
    first = run_first[order[i]]
    while i < j:
        first = wp.min(first, run_first[order[i]])
        i += 1
    return first


@wp.kernel(enable_backward=False)
def _dense_keys(vincl: wp.array(dtype=wp.int32), key: wp.array(dtype=wp.int64), n: int, chunk: int):
    # Axis-by-axis path: replace the last axis key by the voxel rank so that equal keys mean one voxel.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        key[i] = wp.int64(vincl[i])
        i += 1


@wp.kernel(enable_backward=False)
def _voxels_seq(points: wp.array(dtype=wp.vec3), inv: wp.float64, packed: bool, lx: wp.int64, ly: wp.int64,
                lz: wp.int64, sx: wp.int64, sy: wp.int64, key: wp.array(dtype=wp.int64),
                order: wp.array(dtype=wp.int32), run_first: wp.array(dtype=wp.int32),
                run_sum: wp.array(dtype=wp.vec3d), run_count: wp.array(dtype=wp.int32),
                run_voxel: wp.array(dtype=wp.int32), min_points: int, centroids: wp.array(dtype=wp.vec3),
                counts: wp.array(dtype=wp.int32), keys: wp.array(dtype=wp.int64), n_out: wp.array(dtype=wp.int32),
                n: int):
    # Sorted runs with equal keys are one voxel; kept voxels are written in order.
    o = int(0)
    i = int(0)
    my = (wp.int64(1) << (sx - sy)) - wp.int64(1)
    mz = (wp.int64(1) << sy) - wp.int64(1)
    while i < n:
        s = wp.vec3d()
        c = int(0)
        k = key[i]
        j = i
        while j < n:
            if j > i:
                if key[j] != k:
                    break
            r = order[j]
            s += run_sum[r]
            c += run_count[r]
            j += 1
        v = int(-1)
        if c >= min_points:
            v = o
            centroids[o] = _mean(s, c)
            counts[o] = c
            if packed:
                keys[3 * o + 0] = (k >> sx) + lx
                keys[3 * o + 1] = ((k >> sy) & my) + ly
                keys[3 * o + 2] = (k & mz) + lz
            else:
                q = points[_first_point(order, run_first, i, j)]
                keys[3 * o + 0] = cell_coord(q[0], inv)
                keys[3 * o + 1] = cell_coord(q[1], inv)
                keys[3 * o + 2] = cell_coord(q[2], inv)
            o += 1
        while i < j:
            run_voxel[order[i]] = v
            i += 1
    n_out[0] = o


@wp.kernel(enable_backward=False)
def _voxel_ids_seq(key: wp.array(dtype=wp.int64), order: wp.array(dtype=wp.int32),
                   run_voxel: wp.array(dtype=wp.int32), vox_key: wp.array(dtype=wp.int64),
                   vox_sum: wp.array(dtype=wp.vec3d), vox_count: wp.array(dtype=wp.int32),
                   n_vox: wp.array(dtype=wp.int32), n: int):
    # Packed keys, CPU plan, step 1 of 3: along the sorted runs a new voxel starts where the key
    # changes; each run learns its voxel with one scattered write (gathering every run's sums in
    # sorted order, three scattered reads, is what made a shuffled million points slow).
    v = int(-1)
    prev = wp.int64(-1)
    i = int(0)
    while i < n:
        k = key[i]
        if v < 0 or k != prev:
            v += 1
            vox_key[v] = k
            vox_sum[v] = wp.vec3d()
            vox_count[v] = 0
            prev = k
        run_voxel[order[i]] = v
        i += 1
    n_vox[0] = v + 1


@wp.kernel(enable_backward=False)
def _voxel_sums_seq(run_voxel: wp.array(dtype=wp.int32), run_sum: wp.array(dtype=wp.vec3d),
                    run_count: wp.array(dtype=wp.int32), vox_sum: wp.array(dtype=wp.vec3d),
                    vox_count: wp.array(dtype=wp.int32), n: int):
    # Step 2: the runs in input order add into their voxel (the voxel arrays are small enough to
    # stay in cache). The stable sort kept a voxel's runs in input order, so every sum is added
    # in the same order as before, to the last bit.
    r = int(0)
    while r < n:
        v = run_voxel[r]
        vox_sum[v] += run_sum[r]
        vox_count[v] += run_count[r]
        r += 1


@wp.kernel(enable_backward=False)
def _voxel_out_seq(vox_key: wp.array(dtype=wp.int64), vox_sum: wp.array(dtype=wp.vec3d),
                   vox_count: wp.array(dtype=wp.int32), n_vox: wp.array(dtype=wp.int32), min_points: int,
                   lx: wp.int64, ly: wp.int64, lz: wp.int64, sx: wp.int64, sy: wp.int64,
                   centroids: wp.array(dtype=wp.vec3), counts: wp.array(dtype=wp.int32),
                   keys: wp.array(dtype=wp.int64), vmap: wp.array(dtype=wp.int32), n_out: wp.array(dtype=wp.int32)):
    # Step 3: kept voxels (min_points) written in key order; vmap renumbers the runs' voxels.
    my = (wp.int64(1) << (sx - sy)) - wp.int64(1)
    mz = (wp.int64(1) << sy) - wp.int64(1)
    o = int(0)
    v = int(0)
    while v < n_vox[0]:
        c = vox_count[v]
        vmap[v] = -1
        if c >= min_points:
            k = vox_key[v]
            centroids[o] = _mean(vox_sum[v], c)
            counts[o] = c
            keys[3 * o + 0] = (k >> sx) + lx
            keys[3 * o + 1] = ((k >> sy) & my) + ly
            keys[3 * o + 2] = (k & mz) + lz
            vmap[v] = o
            o += 1
        v += 1
    n_out[0] = o


@wp.kernel(enable_backward=False)
def _voxel_flags(points: wp.array(dtype=wp.vec3), inv: wp.float64, packed: bool, key: wp.array(dtype=wp.int64),
                 order: wp.array(dtype=wp.int32), run_first: wp.array(dtype=wp.int32),
                 flag: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        f = 1
        if i > 0:
            if _same_voxel(points, inv, packed, key, run_first, order, i, i - 1):
                f = 0
        flag[i] = f
        i += 1


@wp.kernel(enable_backward=False)
def _voxels_par(vflag: wp.array(dtype=wp.int32), vincl: wp.array(dtype=wp.int32), order: wp.array(dtype=wp.int32),
                run_first: wp.array(dtype=wp.int32), run_sum: wp.array(dtype=wp.vec3d),
                run_count: wp.array(dtype=wp.int32), run_voxel: wp.array(dtype=wp.int32),
                vox_sum: wp.array(dtype=wp.vec3d), vox_count: wp.array(dtype=wp.int32),
                vox_first: wp.array(dtype=wp.int32), vox_start: wp.array(dtype=wp.int32),
                keep: wp.array(dtype=wp.int32), min_points: int, n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        if vflag[i] == 1:
            v = vincl[i] - 1
            s = wp.vec3d()
            c = int(0)
            first = run_first[order[i]]
            j = i
            while j < n:
                if j > i and vflag[j] == 1:
                    break
                r = order[j]
                s += run_sum[r]
                c += run_count[r]
                run_voxel[r] = v
                first = wp.min(first, run_first[r])
                j += 1
            vox_sum[v] = s
            vox_count[v] = c
            vox_first[v] = first
            vox_start[v] = i
            k = 0
            if c >= min_points:
                k = 1
            keep[v] = k
        i += 1


@wp.kernel(enable_backward=False)
def _outputs_par(points: wp.array(dtype=wp.vec3), inv: wp.float64, packed: bool, lx: wp.int64, ly: wp.int64,
                 lz: wp.int64, sx: wp.int64, sy: wp.int64, key: wp.array(dtype=wp.int64),
                 vox_sum: wp.array(dtype=wp.vec3d), vox_count: wp.array(dtype=wp.int32),
                 vox_first: wp.array(dtype=wp.int32), vox_start: wp.array(dtype=wp.int32),
                 keep: wp.array(dtype=wp.int32), kincl: wp.array(dtype=wp.int32),
                 centroids: wp.array(dtype=wp.vec3), counts: wp.array(dtype=wp.int32),
                 keys: wp.array(dtype=wp.int64), vmap: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        o = int(-1)
        if keep[i] == 1:
            o = kincl[i] - 1
            c = vox_count[i]
            centroids[o] = _mean(vox_sum[i], c)
            counts[o] = c
            for a in range(3):
                keys[3 * o + a] = _voxel_key(points, inv, packed, key[vox_start[i]], vox_first[i], lx, ly, lz, sx,
                                             sy, a)
        vmap[i] = o
        i += 1


@wp.kernel(enable_backward=False)
def _remap_runs(run_voxel: wp.array(dtype=wp.int32), vmap: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        run_voxel[i] = vmap[run_voxel[i]]
        i += 1


@wp.kernel(enable_backward=False)
def _point_voxel(point_run: wp.array(dtype=wp.int32), run_voxel: wp.array(dtype=wp.int32),
                 out: wp.array(dtype=wp.int32), n: int, chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        r = point_run[i]
        o = int(-1)
        if r >= 0:
            o = run_voxel[r]
        out[i] = o
        i += 1


# ----------------------------------------------------------------------------- host side

class _Engine(ChunkedEngine):
    """Buffers and launches of the voxel grid on one device.

    ``parallel`` picks the CUDA launch plan (default: on CUDA devices only).
    """

    def _single(self, kernel, inputs: list) -> None:
        self._launch_single(kernel, inputs)

    def run(self, points: Any, leaf_size: float, min_points: int) -> VoxelResult:
        c = self.cache
        pts = as_points(points)
        pts_d = to_device(c, "points", pts, wp.vec3)
        n = int(pts_d.shape[0])
        empty = VoxelResult(np.zeros((0, 3), np.float32), np.zeros(0, np.int32), np.full(n, -1, np.int32),
                            np.zeros((0, 3), np.int64))
        if n == 0:
            return empty
        inv_f = inverse_leaf(leaf_size)
        inv = wp.float64(inv_f)
        lo_h, hi_h, n_finite = bounding_box(self, pts_d, n)
        if n_finite == 0:
            return empty
        if max(np.abs(lo_h).max(), np.abs(hi_h).max()) * inv_f >= _COORD_LIMIT:
            raise InputError(f"voxel grid: leaf size {leaf_size} m is too small for coordinates of this cloud "
                             f"(|p| / leaf exceeds 2^62)")
        kmin = np.floor(lo_h * inv_f).astype(np.int64)  # floor(x * inv) is monotonic in x
        kmax = np.floor(hi_h * inv_f).astype(np.int64)
        bits = [bit_width(int(kmax[a]) - int(kmin[a])) for a in range(3)]
        packed = sum(bits) <= 63
        lx, ly, lz = (wp.int64(int(v)) for v in kmin)
        sy, sx = wp.int64(bits[2]), wp.int64(bits[1] + bits[2])
        key_args = [inv, lx, ly, lz, sx, sy, packed]

        point_run = c.get("point_run", n, wp.int32)
        run_key = c.get("run_key", 2 * n, wp.int64)
        run_val = c.get("run_val", 2 * n, wp.int32)
        run_first = c.get("run_first", n, wp.int32)
        run_sum = c.get("run_sum", n, wp.vec3d)
        run_count = c.get("run_count", n, wp.int32)
        if self.parallel:
            pkey = c.get("pkey", n, wp.int64)
            flag = c.get("flag", n, wp.int32)
            self._launch(_run_flags, n, [pts_d, *key_args, pkey, flag])
            incl, n_runs = inclusive_scan(c, "incl", flag, n)
            self._launch(_runs_par, n, [pts_d, pkey, flag, incl, point_run, run_key, run_val, run_first, run_sum,
                                        run_count])
        else:
            counter = c.get("n_runs", 1, wp.int32)
            self._single(_runs_seq, [pts_d, *key_args, point_run, run_key, run_val, run_first, run_sum, run_count,
                                     counter, n])
            n_runs = int(counter.numpy()[0])
        r = n_runs
        if r == 0:
            return empty
        if packed:
            sort_pairs(c, run_key, run_val, r, sum(bits))
        else:
            for axis in (2, 1, 0):  # LSD over axes: z, then y, then x (each sort is stable)
                self._launch(_axis_keys, r, [pts_d, inv, wp.int64(int(kmin[axis])), axis, run_first, run_val,
                                             run_key])
                sort_pairs(c, run_key, run_val, r, bits[axis])
            if not self.parallel:
                vflag = c.get("vflag", r, wp.int32)
                self._launch(_voxel_flags, r, [pts_d, inv, packed, run_key, run_val, run_first, vflag])
                vincl, _ = inclusive_scan(c, "vincl", vflag, r)
                self._launch(_dense_keys, r, [vincl, run_key])

        run_voxel = c.get("run_voxel", r, wp.int32)
        vox_args = [pts_d, inv, packed, lx, ly, lz, sx, sy, run_key]
        if self.parallel:
            vflag = c.get("vflag", r, wp.int32)
            self._launch(_voxel_flags, r, [pts_d, inv, packed, run_key, run_val, run_first, vflag])
            vincl, m = inclusive_scan(c, "vincl", vflag, r)
            vox_sum = c.get("vox_sum", m, wp.vec3d)
            vox_count = c.get("vox_count", m, wp.int32)
            vox_first = c.get("vox_first", m, wp.int32)
            vox_start = c.get("vox_start", m, wp.int32)
            keep = c.get("keep", m, wp.int32)
            self._launch(_voxels_par, r, [vflag, vincl, run_val, run_first, run_sum, run_count, run_voxel, vox_sum,
                                          vox_count, vox_first, vox_start, keep, int(min_points)])
            kincl, k = inclusive_scan(c, "kincl", keep, m)
            centroids = c.get("centroids", max(k, 1), wp.vec3)
            counts = c.get("counts", max(k, 1), wp.int32)
            keys = c.get("keys", 3 * max(k, 1), wp.int64)
            vmap = c.get("vmap", m, wp.int32)
            self._launch(_outputs_par, m, [*vox_args, vox_sum, vox_count, vox_first, vox_start, keep, kincl,
                                           centroids, counts, keys, vmap])
            self._launch(_remap_runs, r, [run_voxel, vmap])
        elif packed:
            centroids = c.get("centroids", r, wp.vec3)
            counts = c.get("counts", r, wp.int32)
            keys = c.get("keys", 3 * r, wp.int64)
            n_out = c.get("n_out", 1, wp.int32)
            vox_key, vox_sum = c.get("vox_key", r, wp.int64), c.get("vox_sum", r, wp.vec3d)
            vox_count, n_vox, vmap = c.get("vox_count", r, wp.int32), c.get("n_vox", 1, wp.int32), c.get("vmap", r, wp.int32)
            self._single(_voxel_ids_seq, [run_key, run_val, run_voxel, vox_key, vox_sum, vox_count, n_vox, r])
            self._single(_voxel_sums_seq, [run_voxel, run_sum, run_count, vox_sum, vox_count, r])
            self._single(_voxel_out_seq, [vox_key, vox_sum, vox_count, n_vox, int(min_points), lx, ly, lz, sx, sy,
                                          centroids, counts, keys, vmap, n_out])
            self._launch(_remap_runs, r, [run_voxel, vmap])
            k = int(n_out.numpy()[0])
        else:
            centroids = c.get("centroids", r, wp.vec3)
            counts = c.get("counts", r, wp.int32)
            keys = c.get("keys", 3 * r, wp.int64)
            n_out = c.get("n_out", 1, wp.int32)
            self._single(_voxels_seq, [*vox_args, run_val, run_first, run_sum, run_count, run_voxel, int(min_points),
                                       centroids, counts, keys, n_out, r])
            k = int(n_out.numpy()[0])
        p2v = c.get("p2v", n, wp.int32)
        self._launch(_point_voxel, n, [point_run, run_voxel, p2v])
        return VoxelResult(to_host(centroids, k).reshape(-1, 3), to_host(counts, k), to_host(p2v, n),
                           to_host(keys, 3 * k).reshape(-1, 3))


_ENGINES = ThreadEngines()  # per device and thread


def _engine(device: str) -> _Engine:
    eng = _ENGINES.get(device)
    if eng is None:
        eng = _ENGINES[device] = _Engine(device)
    return eng


class VoxelGrid:
    """Reusable voxel-grid filter on one device; ``VoxelGrid(params, device)(points)``.

    Device buffers are kept between calls (grow-only), so streaming frames of a
    steady size allocate nothing after the first.
    """

    def __init__(self, params: VoxelGridParams | None = None, device: str | None = None, *,
                 _parallel: bool | None = None):
        # The PCL-style front end of every kernel module (parameters, device, the module's engine);
        # kept in each class, 3 lines, so that its signature and docstring read on their own.
        self.params = params or VoxelGridParams()
        self.device = resolve_device(device)
        self._engine = _Engine(self.device, _parallel)

    def __call__(self, points: Any) -> VoxelResult:
        """Downsample ``points`` ((N, 3) or (H, W, 3) float32, NaN rows ignored)."""
        return self._engine.run(points, self.params.leaf_size, int(self.params.min_points_per_voxel))


def voxel_downsample(points: Any, leaf_size: float = 0.005, device: str | None = None,
                     min_points_per_voxel: int = 1) -> VoxelResult:
    """One-shot :class:`VoxelGrid`; returns the :class:`VoxelResult` (``.centroids`` are the points).

    Buffers are shared per device (and thread) between calls of this function.
    """
    prm = VoxelGridParams(leaf_size, min_points_per_voxel)
    return _engine(resolve_device(device)).run(points, prm.leaf_size, int(prm.min_points_per_voxel))
