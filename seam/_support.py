"""Branch 1, step 2a: the support plane (table) and what stands on it.

The table is the first of the large planes in view that the camera's optical axis
meets (sequential RANSAC on a uniform pixel subsample, then least-squares refits on
its inliers). Its residuals measure the sensor's
depth noise, modelled as ``sigma(z) = k z^2`` (stereo and ToF noise both grow
about that fast), so the thresholds below are in noise sigmas, not millimetres
tuned to one camera.

Height above the table ``h = n . p + d`` (``n`` towards the camera). A pixel seeds
an object when ``h > seed_sigma * sigma(z)``; objects grow over connected pixels
with ``h > grow_sigma * sigma(z)`` (hysteresis, as Canny does with edges), which
keeps thin plates lying on the table but not the table's own noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.kernels import OrganizedComponentParams, PlaneFit, RansacParams, fit_plane, organized_components
from weldseam.kernels.depth_discontinuities import DepthDiscontinuityParams, depth_discontinuities
from weldseam.kernels.plane_height import GROW, OVER, SEED, TABLE, PlaneHeight, PlaneHeightParams
from weldseam.seam._roi import workpiece_roi


@dataclass(frozen=True)
class Support:
    """The table: ``plane`` (a, b, c, d) with unit normal towards the camera,
    ``noise_k`` (sigma = noise_k z^2, metres), ``height`` (H, W) above it (NaN invalid),
    ``table_mask`` (H, W) pixels on the table, ``object_mask`` (H, W) standing on it."""

    plane: np.ndarray
    noise_k: float
    height: np.ndarray
    table_mask: np.ndarray
    object_mask: np.ndarray
    inliers: int = 0
    """Pixels (of the refits' sample) within the band of the plane where it was found:
    what a tracked plane must still hold on a later frame."""
    found_by: str = "ransac"
    """"ransac" (searched), "tracked" (the last frame's plane, refitted) or "given" (a prior)."""
    outline: tuple | None = None
    """The table's visible outline ``(hull (m, 2), e1, e2)`` (:func:`_table_outline`), None when
    too little table was seen; a tracked plane keeps the outline of the frame that found it."""


TRACK_KEEP = 0.8  # a tracked table plane must still hold this share of the pixels it held


PLATFORM_MAX_TILT_DEG = 10.0  # a table top is level with the floor it stands on, within this


def _rise(p: np.ndarray, q: np.ndarray) -> float:
    """How far plane ``p`` lies above plane ``q`` (m), towards the camera, when the two are level
    (normals, both towards the camera, within ``PLATFORM_MAX_TILT_DEG``); NaN when they are not.
    The camera's height over a plane is its ``d``."""
    if np.dot(p[:3], q[:3]) < np.cos(np.radians(PLATFORM_MAX_TILT_DEG)):
        return np.nan
    return float(q[3] - p[3])


def _fit(points: np.ndarray, among: np.ndarray, threshold: float, iterations: int, seed: int,
         device: str | None) -> tuple[int, np.ndarray, np.ndarray] | None:
    """RANSAC on ``points[among]``: (inlier count, plane (a, b, c, d) with the camera on its
    positive side, the inliers' indices into ``points``); None when ``among`` holds too few."""
    idx = np.flatnonzero(among)
    if len(idx) < 3:
        return None
    fit = fit_plane(points[idx], RansacParams(distance_threshold=threshold, max_iterations=iterations, seed=seed),
                    device=device)
    plane = np.asarray(fit.model, dtype=np.float64)
    if plane[3] < 0:  # the camera (origin) is on the positive side
        plane = -plane
    return fit.n_inliers, plane, idx[fit.inliers]


def _platform_band(points: np.ndarray, among: np.ndarray, base: np.ndarray, min_rise: float, width: float,
                   min_count: float) -> np.ndarray | None:
    """Of ``points[among]``, those within 1.5 ``width`` of the most populated height over plane
    ``base`` above ``min_rise`` (histogram bins ``width`` wide); None when the peak bin and its two
    neighbours hold fewer than ``min_count`` points, or ``min_rise`` is infinite."""
    if not np.isfinite(min_rise):
        return None
    h = points[:, 0] * base[0] + points[:, 1] * base[1] + points[:, 2] * base[2] + base[3]
    high = among & (h > min_rise)
    if np.count_nonzero(high) < min_count:
        return None
    bins = np.floor(h[high] / width).astype(np.int64)
    lo = int(bins.min())
    counts = np.bincount(bins - lo)
    peak = int(np.argmax(counts))
    if counts[max(peak - 1, 0):peak + 2].sum() < min_count:
        return None
    centre = (peak + lo + 0.5) * width
    return high & (np.abs(h - centre) <= 1.5 * width)


def _support_plane(points: np.ndarray, threshold: float, iterations: int, device: str | None,
                   rival_fraction: float, max_planes: int, min_fraction: float = 0.05,
                   max_object_height: float = np.inf) -> np.ndarray | None:
    """The table among the large planes in view: (a, b, c, d), normal towards the camera.

    Sequential RANSAC finds up to ``max_planes`` planes holding at least
    ``min_fraction`` of the pixels each. A floor seen past the table, or a wall behind
    it, can hold as many pixels; the table is the first plane the camera's optical axis
    meets (ray ``t (0, 0, 1)``, at ``t = d / -c``) among those holding at least
    ``rival_fraction`` as many pixels as the largest: the camera is aimed at the workpiece
    on the table, so its axis reaches the table before the floor under it or any wall of
    the room (plates lying on the table are nearer, but hold far fewer pixels). A smaller
    plane level with a rival and raised over it by more than ``max_object_height`` counts as
    a rival too: a table top over the floor, which a camera 1.2 m away at 30-45 deg elevation
    sees as less than ``rival_fraction`` of the floor's pixels (nothing standing on the floor
    is that tall a workpiece). A plane level with another and less than ``max_object_height``
    above it (plates lying on the table) stands on it and is never the support. A plane
    the axis does not meet (``c >= 0``) is taken only when no plane is met.
    """
    remaining = np.ones(len(points), dtype=bool)
    planes = []
    for k in range(max_planes):
        left = int(remaining.sum())
        if left < min_fraction * len(points):
            break
        if planes and left < rival_fraction * max(n for n, _ in planes):
            break  # no plane among the rest can hold enough pixels to be a rival: the search ends
        fit = _fit(points, remaining, threshold, iterations, k, device)
        if fit is None or fit[0] < min_fraction * len(points):
            break
        planes.append(fit[:2])
        remaining[fit[2]] = False
    if not planes:
        return None
    # A platform over the largest plane (a table over the floor) may hold too few pixels to be
    # searched for above; it is level with that plane, so its points pile up at one height over it:
    # one RANSAC on the pixels of that height band, and only where the band holds enough of them.
    largest = max(planes, key=lambda t: t[0])[1]
    band = _platform_band(points, remaining, largest, max_object_height, threshold, min_fraction * len(points))
    if band is not None:
        fit = _fit(points, band, threshold, iterations, max_planes, device)
        if fit is not None and fit[0] >= min_fraction * len(points) and _rise(fit[1], largest) > max_object_height:
            planes.append(fit[:2])
    most = max(n for n, _ in planes)
    rivals = [p for n, p in planes if n >= rival_fraction * most]
    rivals += [p for n, p in planes if n < rival_fraction * most
               and any(_rise(p, q) > max_object_height for q in rivals)]
    # What lies level on another plane, less than an object's height above it (plates on the
    # table, a box's top), stands on it: it is no support, however many pixels it holds.
    rivals = [p for p in rivals if not any(0.0 < _rise(p, q) <= max_object_height for _, q in planes)] or rivals

    def along_axis(p: np.ndarray) -> float:
        return float(p[3] / -p[2]) if p[2] < -1e-6 else np.inf

    return min(rivals, key=along_axis)


def plane_height_params(table) -> PlaneHeightParams:
    """The height classifier's thresholds from the ``[table]`` parameters."""
    return PlaneHeightParams(seed_sigma=table.seed_sigma, grow_sigma=table.grow_sigma, min_height=table.min_height,
                             max_height=table.max_object_height)


def find_support(points: np.ndarray, valid: np.ndarray, params, device: str | None,
                 plane_height: PlaneHeight, plane_fit: PlaneFit, prior: np.ndarray | None = None,
                 tracked: Support | None = None, min_object: int = 1, exact: bool = False) -> Support | None:
    """Fit the table plane of an organized cloud ``points (H, W, 3)``; None if there is none.

    ``plane_fit`` refits the plane and measures the noise; ``plane_height`` (its thresholds
    from ``params.table``) classifies the pixels by their height above it. ``prior``
    (a, b, c, d), when the caller knows the table already (a scan's virtual view is built
    over it), replaces the RANSAC search; the least-squares refits (unless ``exact``) and the noise
    estimate run as on any frame. ``tracked``, the last frame's support (a camera that does not
    move), replaces the search as long as its plane still holds ``TRACK_KEEP`` of the pixels
    it held; a moved camera or table fails that and RANSAC runs. Objects are components of at
    least ``min_object`` pixels. ``exact`` (with a ``prior``): the image was built over that plane
    (a scan's virtual view), so it is not refitted, and the whole image lies over the table (no
    outline); the noise is still measured on the image's own pixels."""
    # The table dominates the IMAGE, not 3-D space (a far floor has more square metres
    # in view): RANSAC runs on a uniform pixel subsample, not on voxels.
    step = max(1, int(np.sqrt(valid.size / 20000)))
    if np.count_nonzero(valid) < 500:
        return None
    sub = points[::step, ::step][valid[::step, ::step]]
    coarse = sub if len(sub) >= 500 else points[valid]
    zmed = float(np.median(coarse[:, 2]))
    thr0 = params.table.distance_threshold or max(0.004, 0.008 * zmed)
    # The refits and the noise estimate need tens of thousands of points, not all of them:
    # every ``fine``-th row and column, reduced on the device (kernels.plane_fit).
    fine = max(1, int(np.sqrt(valid.size / 40000)))
    exact = exact and prior is not None
    plane, refits, held, found_by = None, 0 if exact else 2, 0, "ransac"
    if prior is not None:
        found_by = "given"
        plane = np.asarray(prior, dtype=np.float64)
        plane = plane / np.linalg.norm(plane[:3])
        plane = -plane if plane[3] < 0 else plane
    elif tracked is not None and tracked.inliers and tracked.height.shape == valid.shape:
        # Against the count of the frame where RANSAC found the plane, not the last frame's:
        # a slow loss does not ratchet the bar down.
        count, refit = plane_fit.refit(points, valid, tracked.plane, stride=fine, band=thr0)
        if count >= TRACK_KEEP * tracked.inliers:
            plane, refits, held, found_by = refit, 1, tracked.inliers, "tracked"
    if plane is None:
        plane = _support_plane(coarse, thr0, params.table.max_iterations, device, params.table.rival_fraction,
                               params.table.max_planes, max_object_height=params.table.max_object_height)
    if plane is None:
        return None
    for _ in range(refits):
        count, plane = plane_fit.refit(points, valid, plane, stride=fine, band=thr0)
        held = held or count
        if count < 100:
            return None
    count, r_median = plane_fit.noise_scale(points, valid, plane, fine, thr0)
    if count < 100:
        return None
    held = held or count
    k = max(1.4826 * r_median, 2e-4)  # 0.2 mm at 1 m: no real sensor is better
    if not params.table.distance_threshold and not exact:
        # Final inlier band from the measured noise.
        _, plane = plane_fit.refit(points, valid, plane, stride=fine, band_k=3.0 * k, band_min=0.002)
    height, flags = plane_height.classify(points, valid, plane.astype(np.float32), k)
    table = (flags & TABLE) != 0
    # Only what stands ON the table: above the table's outline, not beyond its far edge.
    # The outline is the table's largest connected patch: the plane extended also grazes
    # walls and the floor along lines that are not table.
    # (Found on a half-resolution grid: only its outline matters.) A tracked plane is the same
    # table seen from the same camera: its outline is the one found with it (11-12 ms a frame
    # on this CPU), which a part moving over the table's edge cannot erode either.
    if found_by == "tracked":
        outline = tracked.outline
    elif exact:
        outline = None
    else:
        patches = organized_components(points[::2, ::2], table[::2, ::2], OrganizedComponentParams(
                                       distance_threshold=0.0, depth_factor=0.04, connectivity=8), device=device)
        table_patch = np.zeros_like(table)
        table_patch[::2, ::2] = patches.labels == 0
        outline = _table_outline(points, plane, table_patch)
    if outline is None:
        grow = (flags & GROW) != 0
    else:
        flags = plane_height.over(*outline)
        grow = (flags & OVER) != 0
    seed = (flags & SEED) != 0
    # Components only where something grows: its bounding box holds every union
    # (pixels outside it are not nodes), a few per cent of the frame.
    box = workpiece_roi(grow, 0)
    if box is None:
        objects = np.zeros_like(grow)
    else:
        # Specks of a few pixels over the table (sensor noise) are no objects: a ToF frame
        # has a hundred of them, and they would stretch the objects' rectangle over the frame.
        comps = organized_components(box.crop(points), box.crop(grow), OrganizedComponentParams(
                                     distance_threshold=0.0, depth_factor=0.02, connectivity=8,
                                     min_size=max(1, int(min_object))), device=device)
        labels = comps.labels
        seeded = np.zeros(max(len(comps.sizes), 1), dtype=bool)
        seeded[labels[box.crop(seed) & (labels >= 0)]] = True
        objects = box.paste((labels >= 0) & seeded[np.maximum(labels, 0)])
    return Support(plane=plane, noise_k=k, height=height, table_mask=table & ~objects, object_mask=objects,
                   inliers=held, found_by=found_by, outline=outline)


def _hull(xy: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain), counter-clockwise, (k, 2).

    Only the extreme points of each x column can be hull vertices, so the chain
    runs over those (a few hundred) instead of every input point.
    """
    cols, inv = np.unique(xy[:, 0], return_inverse=True)
    lo = np.full(len(cols), np.inf)
    hi = np.full(len(cols), -np.inf)
    np.minimum.at(lo, inv, xy[:, 1])
    np.maximum.at(hi, inv, xy[:, 1])
    pts = sorted(set(zip(cols.tolist(), lo.tolist())) | set(zip(cols.tolist(), hi.tolist())))
    if len(pts) < 3:
        return np.array(pts)

    def half(points):
        out: list = []
        for p in points:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _table_outline(points: np.ndarray, plane: np.ndarray, table: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The table's visible outline: its convex hull (m, 2) in plane coordinates along
    ``e1``, ``e2`` (both returned); None when too little table is seen to draw one."""
    n = plane[:3]
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    on_table = np.flatnonzero(table.reshape(-1))
    if len(on_table) < 50:
        return None
    tp = points.reshape(-1, 3)[on_table[::max(1, len(on_table) // 5000)]].astype(np.float64)
    # Coarse cells (1 cm) keep the hull small; the outline is what matters.
    hull = _hull(np.round(_in_plane(tp, e1, e2) / 0.01) * 0.01)
    if len(hull) < 3:
        return None
    return hull, e1, e2


def _in_plane(p: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Coordinates (n, 2) of ``p (n, 3)`` along ``e1``, ``e2`` (elementwise: no BLAS pool)."""
    x = p[:, 0] * e1[0] + p[:, 1] * e1[1] + p[:, 2] * e1[2]
    y = p[:, 0] * e2[0] + p[:, 1] * e2[1] + p[:, 2] * e2[2]
    return np.stack([x, y], axis=1)


def remove_flying_pixels(points: np.ndarray, valid: np.ndarray, footprint_factor: float, focal: float,
                         min_neighbors: int = 3, device: str | None = "cpu") -> np.ndarray:
    """Mask of valid pixels that are not flying pixels (:mod:`weldseam.kernels.depth_discontinuities`)."""
    prm = DepthDiscontinuityParams(focal=focal, footprint_factor=footprint_factor, min_neighbors=min_neighbors)
    return depth_discontinuities(prm, device).surface(points, valid)
