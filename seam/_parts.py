"""Branch 1, steps 2b-4: the workpiece and its two halves.

The objects on the table are split into parts where the surface is broken:

- depth discontinuities: neighbouring pixels farther apart in 3-D than
  ``jump_factor`` pixel footprints (a gap seen as a step or as the table behind
  it, one half occluding the other);
- concave creases: high-curvature edges across which the normals converge
  (touching parts: fillet and lap joints). Convex creases (a half's own rims and
  corners) do not split.

These barrier pixels are removed and the rest falls into connected components
(organized Euclidean components: image neighbours joined when closer than
``cluster.jump_factor`` pixel footprints in 3-D; the organized counterpart of the paper's
voxel clustering, which at 8 mm merges the halves where a curved cut brings them
within a few millimetres). The workpiece is the pair of components with the
longest stretch within ``max_gap`` of each other (clutter stands alone); every
other object pixel then joins the nearer of the two, so the rims removed as
barrier come back to their half. Where no pair is found, the components are
looked for once more with the mask shrunk by a pixel, then (bounded by the depth
jumps only) by one, two and three: a bridge across an open gap (a stereo filter's, a
few pixels along the gap) no longer joins the halves, while a split through the object itself (its pixels all the way
between the two pieces), a sliver split off one half or two flat plates one over
the other (a lap: the strip the upper plate hides is no gap) is refused, and
such a seam must pass ``confidence.min_bridged``. With no such pair the caller looks for a contact
line inside one object (``_contact``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.cloud.pixels import dilate, erode
from weldseam.kernels import (LabelProximity, OrganizedComponentParams, concave_creases, nearest_neighbor,
                              organized_components)
from weldseam.kernels.depth_discontinuities import DepthDiscontinuityParams, depth_discontinuities
from weldseam.seam._groove import MAD_TO_SIGMA, _robust_plane


# A split found only once the mask is shrunk (a bridge across the gap) must divide the object
# into two halves of a size, BRIDGE_MIN_BALANCE of each other (not a sliver of one), that face
# each other across an open gap: of the lines from one core's border to the other core, within
# BRIDGE_REACH_PX, at least BRIDGE_MIN_OPEN cross a pixel that is not the object's or is a barrier.
BRIDGE_MIN_BALANCE = 0.25
BRIDGE_REACH_PX = 6
BRIDGE_MAX_ERODE_PX = 3
BRIDGE_MIN_OPEN = 2.0 / 3.0
STACKED_MAX_TILT_DEG = 10.0


@dataclass
class Part:
    """One workpiece half: ``pixels`` (flat image indices) and their ``points`` (n, 3)."""

    pixels: np.ndarray
    points: np.ndarray


@dataclass
class Workpiece:
    parts: list[Part]
    reason: str = ""
    joint: str = "butt"
    barrier: np.ndarray | None = None
    objects: list | None = None
    jumps: np.ndarray | None = None
    concave: np.ndarray | None = None
    bridged: bool = False
    """The halves were told apart only with the mask shrunk by 1-3 pixels (a bridge across the gap)."""


def depth_jumps(points: np.ndarray, valid: np.ndarray, mask: np.ndarray, focal: float,
                factor: float, device: str | None = "cpu") -> np.ndarray:
    """Pixels of ``mask`` on either side of a depth discontinuity
    (slope-aware: :mod:`weldseam.kernels.depth_discontinuities`)."""
    near_mask = dilate(mask, 1)  # a jump marks both of its pixels: one may lie just outside
    return depth_discontinuities(DepthDiscontinuityParams(focal=focal, jump_factor=factor), device).jumps(
        points, valid, where=near_mask) & mask


def _best_pair(flat: np.ndarray, members: list[np.ndarray], reach: float, min_fraction: float, stride: int,
               proximity: LabelProximity) -> tuple[int, int, int] | None:
    """The pair of components with most points within ``reach`` of the other: (strength, i, j).

    Every ``stride``-th point of each component asks which other components lie within
    ``reach`` (the count is a measure of length, not an exact figure), all pairs in one pass.
    """
    k = len(members)
    if k < 2:
        return None
    sizes = np.array([len(m) for m in members])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    queries = np.concatenate([s + np.arange(0, n, stride) for s, n in zip(starts, sizes)])
    labels = np.repeat(np.arange(k, dtype=np.int32), sizes)
    counts = proximity(flat[np.concatenate(members)], labels, queries, reach, k)
    best = None
    for i in range(k):
        for j in range(i + 1, k):
            if min(sizes[i], sizes[j]) < min_fraction * max(sizes[i], sizes[j]):
                continue
            strength = stride * int(counts[i, j] + counts[j, i])
            if strength > 0 and (best is None or strength > best[0]):
                best = (strength, i, j)
    return best


def _open_share(a: np.ndarray, b: np.ndarray, open_px: np.ndarray, reach: int, device: str | None) -> float:
    """Of core ``a``'s border pixels with a pixel of core ``b`` within ``reach`` pixels (flat
    indices into ``open_px`` (H, W)), the share whose straight line to the nearest one crosses
    an ``open_px`` pixel (no object, or a barrier). NaN when none faces ``b``."""
    h, w = open_px.shape
    in_a = np.zeros(h * w, dtype=bool)
    in_a[a] = True
    in_a = in_a.reshape(h, w)
    border = np.flatnonzero((in_a & ~erode(in_a, 1)).reshape(-1))
    ya, xa = np.divmod(border, w)
    yb, xb = np.divmod(b, w)
    q = np.stack([xa, ya, np.zeros_like(xa)], axis=1).astype(np.float32)
    t = np.stack([xb, yb, np.zeros_like(xb)], axis=1).astype(np.float32)
    _, k = nearest_neighbor(q, t, float(reach), device=device)
    facing = k >= 0
    if not facing.any():
        return float("nan")
    ya, xa, k = ya[facing], xa[facing], k[facing]
    crossed = np.zeros(len(k), dtype=bool)
    for f in np.linspace(0.0, 1.0, 2 * reach + 1)[1:-1]:
        y = np.rint(ya + f * (yb[k] - ya)).astype(int)
        x = np.rint(xa + f * (xb[k] - xa)).astype(int)
        crossed |= open_px[y, x]
    return float(crossed.mean())


def _stacked(a: np.ndarray, b: np.ndarray, min_step: float) -> bool:
    """Whether points ``a`` and ``b`` (n, 3) are two flat plates one over the other (a lap): their
    planes parallel within ``STACKED_MAX_TILT_DEG`` and at least ``min_step`` apart, each part
    within half that offset of its own plane (robust sigma). The strip the upper plate hides of
    the lower one is then no gap: the weld lies at the step's foot, not down that strip's middle."""
    if len(a) < 10 or len(b) < 10:
        return False
    ca, na = _robust_plane(a)
    cb, nb = _robust_plane(b)
    if abs(float(na @ nb)) < np.cos(np.radians(STACKED_MAX_TILT_DEG)):
        return False
    offset = abs(float(np.median((b - ca) @ na)))
    spread = max(MAD_TO_SIGMA * float(np.median(np.abs((a - ca) @ na))),
                 MAD_TO_SIGMA * float(np.median(np.abs((b - cb) @ nb))))
    return offset >= min_step and spread <= 0.5 * offset


def _groups(labels: np.ndarray, k: int) -> list[np.ndarray]:
    """Flat pixel indices of labels 0 .. k-1, each ascending (one sort, not k passes)."""
    idx = np.flatnonzero((labels >= 0) & (labels < k))
    lab = labels[idx]
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(k + 1))
    return [idx[order[bounds[i]:bounds[i + 1]]] for i in range(k)]


def find_workpiece(points: np.ndarray, valid: np.ndarray, object_mask: np.ndarray, normals: np.ndarray,
                   hc_edges: np.ndarray, focal: float, params, device: str | None,
                   proximity: LabelProximity, bridges: bool = True) -> Workpiece:
    """The workpiece's two halves in ``object_mask`` (H, W); ``bridges`` False where the pixels
    are no sensor's own (a merged scan's virtual view: no matcher or filter blended its gaps)."""
    n_obj = int(object_mask.sum())
    if n_obj < params.cluster.min_cluster_size:
        return Workpiece([], "nothing stands on the table")
    jump_factor = params.cluster.jump_factor
    jumps = depth_jumps(points, valid, object_mask, focal, jump_factor, device=device)
    concave = concave_creases(points, normals, hc_edges, object_mask, focal, device=device)
    barrier = jumps | concave
    flat = points.reshape(-1, 3)
    max_gap = params.interface.max_gap
    min_fraction = params.cluster.min_part_fraction
    min_strength = max(8, int(params.interface.min_seam_length * focal / float(np.median(flat[object_mask.reshape(-1), 2]))))

    def components(mask: np.ndarray, min_size: int) -> list[np.ndarray]:
        join = OrganizedComponentParams(distance_threshold=0.0, depth_factor=jump_factor / focal,
                                        connectivity=8, min_size=min_size)
        comps = organized_components(points, mask, join, device=device)
        return _groups(comps.labels.reshape(-1), min(len(comps.sizes), 8))

    # Objects: whole components of the object mask (the halves of a wide gap are two).
    objects = components(object_mask, params.cluster.min_cluster_size)
    if not objects:
        return Workpiece([], "no object large enough on the table", barrier=barrier)
    z = float(np.median(flat[objects[0], 2]))
    found, bridged = None, False
    # Two parts facing each other across a gap, split where the surface breaks.
    open_mask = object_mask & ~barrier
    cores = components(open_mask, params.cluster.min_cluster_size)
    reach = max_gap + 2.0 * z / focal
    pair = _best_pair(flat, cores, reach, min_fraction, params.cluster.facing_stride, proximity)
    if pair is not None and pair[0] >= min_strength:
        found = (cores[pair[1]], cores[pair[2]])
    # A bridge a pixel or two wide joins the halves where a stereo matcher's median filter
    # closed the gap for a few rows (where it narrows): on a sensor's grid the cores are looked
    # for again with the mask shrunk by a pixel. The split must run along an open gap, not
    # through the object (a neck of one part, cut by the erosion, has object pixels all the way
    # across): see BRIDGE_MIN_OPEN. The bridge's pixels come back below, each to the nearer half.
    # Where the gap is a dashed line (a pixel or two wide, the filter closing it every few rows)
    # the bridges are longer: then only the depth jumps bound the mask, shrunk by up to
    # BRIDGE_MAX_ERODE_PX, one pixel at a time (a stereo frame's noisy surface is riddled with
    # crease marks, which shrinking would turn into cuts through the halves themselves). The
    # first split that passes the tests is taken.
    unbroken = object_mask & ~jumps

    def shrunk():
        """``(shrunk mask, pixels shrunk, the mask it was shrunk from)`` in the order tried."""
        yield erode(open_mask, 1), 1, open_mask
        cut = unbroken
        for k in range(1, BRIDGE_MAX_ERODE_PX + 1):
            cut = erode(cut, 1)  # one pixel more than the last try: the same as shrinking anew
            yield cut, k, unbroken

    for cut, shrink, mask in (shrunk() if bridges and found is None else ()):
        cores = components(cut, params.cluster.min_cluster_size)
        pair = _best_pair(flat, cores, reach, min_fraction, params.cluster.facing_stride, proximity)
        if pair is not None and pair[0] >= min_strength:
            ca, cb = cores[pair[1]], cores[pair[2]]
            balanced = min(len(ca), len(cb)) >= BRIDGE_MIN_BALANCE * max(len(ca), len(cb))
            reach_px = BRIDGE_REACH_PX + 2 * (shrink - 1)  # the cores lie 2 px farther apart per pixel shrunk
            if (balanced and _open_share(ca, cb, ~mask, reach_px, device) >= BRIDGE_MIN_OPEN
                    and not _stacked(flat[ca[::4]], flat[cb[::4]], params.groove.min_step)):
                found, bridged = (ca, cb), True
                break  # before the next, narrower mask is eroded
    if found is None:
        return Workpiece([], "no two parts face each other", barrier=barrier,
                         objects=objects, jumps=jumps, concave=concave)
    core_a, core_b = found
    # Every other object pixel joins the nearer core (the rims removed as barrier come back).
    in_core = np.zeros(object_mask.size, dtype=bool)
    in_core[core_a] = in_core[core_b] = True
    rest = np.flatnonzero(object_mask.reshape(-1) & ~in_core)
    claim = (2.0 + jump_factor) * z / focal + 0.002
    # One search over both cores: the nearest core point's side decides (ties go to A,
    # whose points come first).
    _, k = nearest_neighbor(flat[rest], flat[np.concatenate([core_a, core_b])], claim, device=device)
    to_a = (k >= 0) & (k < len(core_a))
    to_b = k >= len(core_a)
    pa = np.sort(np.concatenate([core_a, rest[to_a]]))
    pb = np.sort(np.concatenate([core_b, rest[to_b]]))
    # The objects and marks travel along: when the two parts turn out not to be a joint, the
    # caller looks for a contact line on the workpiece object instead.
    return Workpiece([Part(pa, flat[pa]), Part(pb, flat[pb])], barrier=barrier, objects=objects, jumps=jumps,
                     concave=concave, bridged=bridged)
