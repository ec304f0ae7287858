"""Beyond the paper: unorganized scans without a sensor origin, re-gridded over their support plane.

A cloud merged from a robot-mounted sensor's views lives in the robot's base
frame; its origin is the robot base, not a sensor. The view is therefore chosen
from the cloud itself:

1. **Support plane.** RANSAC (``weldseam.kernels.fit_plane``, 5 mm) on a
   uniform subsample of ``RANSAC_SAMPLE`` points gives the largest plane (with
   ``up`` given: sequential RANSAC, the largest of up to three planes within
   ``UP_TOLERANCE_DEG`` of it), refit by least squares on its inliers (the
   RANSAC band, then twice 3 sigma). Its unit normal ``n`` points along
   ``up``, or else to the side holding more points over the plane's own extent
   (a table's top hides what is under it; what stands on it is seen). Height
   ``h(p) = n . p + d``; ``sigma`` = 1.4826 MAD of ``h`` over the inliers.
2. **Workpieces.** 1 cm cells on the plane whose points' mean height exceeds
   2 mm, with table cells on all four sides, stand on it; cells joined across
   ``max_gap / 2`` (the halves of one joint stay one candidate) form the
   candidates, largest first (at most ``MAX_CANDIDATES``). Each gets a
   rectangle along its principal axes, widened so that the table holds
   ``TABLE_SHARE`` times the candidate's area (the organized pipeline takes the
   table as the dominant plane of its image), by at least ``MIN_MARGIN_M``.
3. **Virtual camera.** A pinhole camera ``VIRTUAL_HEIGHT_M`` above the
   rectangle's centre looks down ``-n`` (x along the candidate's main axis,
   y = z x x). One pixel is ``sqrt(POINTS_PER_PIXEL / rho)`` at the table,
   ``rho`` the median projected density of the rectangle's points over 1 cm
   cells (points per m^2): so every threshold of the organized pipeline that
   scales with the pixel footprint ``z / f`` scales with the measured point
   spacing ``1 / sqrt(rho)``, and an average pixel receives three points.
   Where scan lines lie farther apart than the points along them, that pixel
   would leave stripes of empty pixels 2-4 px wide: the pixel grows by 25 %
   steps while that shrinks such holes, until they are under 2 % of the
   occupied pixels.
   ``MAX_PIXELS`` caps the image (the pixel grows instead).
4. **Z-buffer**: each pixel holds the mean of its points within
   ``max(3 sigma, 1 px)`` of its nearest one (the first surface, as a camera
   sees it, with the noise of its few points averaged), then single
   holes are filled conservatively: an empty pixel whose two opposite
   neighbours (left-right, up-down or a diagonal) both exist and lie within
   ``max(3 px, 3 mm)`` of each other in depth gets their midpoint, so that a
   missing scan line does not split a part; wider holes, and gaps whose sides
   differ in depth, stay open. Filled pixels own no input point and never
   become seam points.
5. The organized pipeline (``SeamExtractor``) runs on each candidate's image,
   told the support plane it was built over (no RANSAC search for it again)
   and, beyond the largest candidate, not to look for contact lines (they would
   not count there);
   seam points map back to the input points that own their pixels, the path
   and torch directions go back through the camera pose. The selected
   workpiece is the one with the longest seam across a gap, else the longest
   contact line (a seam without a gap counts only on the largest candidate, as
   in the organized pipeline); every candidate is listed under ``workpieces``.
6. **Side views.** The chosen candidate (every candidate, when none shows a
   seam from above) is also seen from ``SIDE_TILT_DEG`` to either side about
   its main axis, which sees the flanks of a loop seam (cylinders, spheres) a
   view from above misses; on a plate joint the side views add rim points the
   view from above sampled more sparsely (gating them off for seams that end
   level cost plates 0.03-0.10 F1 on seeds 2000-2004, so they stay).
   A side view's gap seam that the view from above of the same candidate saw as unbroken
   surface (no hole, no step across it, :func:`contradicted_share`) is dropped: a gap
   breaks the surface seen from any side.
   The seam points of every view whose path meets the chosen path
   (``AGREE_SAMPLES`` samples within ``AGREE_DISTANCE_M``), or whose seam is a gap of
   the chosen one's kind and width (within ``SAME_GAP_RATIO``: the far flank of a loop
   seam, where the two paths need not meet), are
   merged: near the chosen path only where they agree with it, beyond it only
   where the chosen view could not see (the flanks); the path is the chosen
   view's (preferring the view from above), continued past either end by the
   longest stretch a fused view's path runs on beyond it (:func:`_extension`).

Without a table (a part clamped in a fixture) pass ``up``: if no plane within
20 deg of it has most points above it, a virtual backdrop plane 5 cm below the
lowest point fills the empty pixels (it owns no input points), so the part
stands out of its background as it does off a table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from weldseam.cloud.frame import CameraIntrinsics, Frame
from weldseam.errors import InputError
from weldseam.kernels import (OrganizedComponentParams, RansacParams, fit_plane, nearest_neighbor,
                              organized_components)
from weldseam.kernels.zbuffer import zbuffer
from weldseam.seam._result import SeamResult

VIEWS = ("auto", "support_plane", "sensor", "origin")
OUTPUT_FRAMES = ("world", "camera")
VIRTUAL_HEIGHT_M = 0.5       # camera above the support plane (the organized pipeline's table band is 4 mm up to 0.5 m)
POINTS_PER_PIXEL = 3.0       # mean points per pixel: few empty pixels where the density halves, noise / sqrt(3)
PIXEL_STEPS = 5              # growth steps of the pixel against scan-line stripes
PIXEL_GROWTH = 1.25
MAX_STRIPE_HOLES = 0.02      # of the occupied pixels
MAX_PIXELS = 90_000          # the image follows the workpiece; past this the pixel grows
OBJECT_CELL_M = 0.01         # cells of the candidate map on the plane
TABLE_SHARE = 5.0            # table area per candidate area inside the crop
MIN_MARGIN_M = 0.04
MAX_MARGIN_M = 0.25
MAX_CANDIDATES = 4           # the workpiece and up to three clutter objects
SIDE_TILT_DEG = 45.0         # side views of the chosen candidate, turned about its main axis
AGREE_SAMPLES = 10
AGREE_DISTANCE_M = 0.005
COVERED_M = 0.01             # a side view's seam point this near the chosen path must agree with it
EXTEND_JOIN_M = 0.01         # another view's path continues the chosen one's end when it meets it this near
EXTEND_MIN_SAMPLES = 5       # a continuation shorter than this (1 mm samples) is left out
EXTEND_TRIM_M = 0.01         # a continuation stops this short of its own path's end
MIN_CANDIDATE_POINTS = 100
OBJECT_MIN_HEIGHT_M = 0.002
UP_TOLERANCE_DEG = 20.0
BACKDROP_BELOW_M = 0.05
SURFACE_SIGMAS = 3.0          # a pixel averages its points within this many plane-noise sigmas behind its nearest,
SURFACE_PIXELS = 1.0          # and at least this many pixels
RANSAC_SAMPLE = 20_000
TOP_REACH_PX = 2              # pixels beyond half the gap either side of a side view's seam, looked at from above
TOP_STEP_SIGMAS = 2.0         # a step across a side view's seam, seen from above, in support-plane sigmas
MIN_TOP_SEEN = 0.3            # of a side view's path, seen from above, for the view from above to judge it
MAX_TOP_CONTRADICTED = 0.5    # of what it saw, unbroken: the side view's gap is refused
SAME_GAP_RATIO = 1.0 / 0.7    # two views' gaps this close (either way) are one joint's


@dataclass
class ScanResult(SeamResult):
    """A :class:`SeamResult` plus how the cloud was viewed (``view``) and every candidate (``workpieces``)."""

    view: dict[str, Any] = field(default_factory=dict)
    workpieces: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out["view"] = self.view
        if self.workpieces:
            out["workpieces"] = self.workpieces
        return out


@dataclass(frozen=True)
class ScanOptions:
    """How to view an unorganized cloud (``Frame.meta["scan"]`` may hold these as a dict).

    view: ``auto`` (sensor when the PCD has a VIEWPOINT other than identity, else
    support_plane), ``support_plane``, ``sensor`` (virtual camera at the VIEWPOINT
    pose) or ``origin`` (virtual camera at the cloud's origin looking along +z).
    up: unit 3-vector in the input frame, or None (the support plane's normal).
    output_frame: ``world`` (the input's own frame) or ``camera`` (the virtual camera's).
    side_views: support_plane view only: also look at the chosen candidate from both sides
    (``SIDE_TILT_DEG`` about its main axis) and add the seam points those views agree on.
    """

    view: str = "auto"
    up: tuple[float, float, float] | None = None
    output_frame: str = "world"
    side_views: bool = True

    def __post_init__(self) -> None:
        if self.view not in VIEWS:
            raise InputError(f"view {self.view!r} is not one of {', '.join(VIEWS)}")
        if self.output_frame not in OUTPUT_FRAMES:
            raise InputError(f"output frame {self.output_frame!r} is not one of {', '.join(OUTPUT_FRAMES)}")
        if self.up is not None:
            u = np.asarray(self.up, dtype=np.float64)
            if u.shape != (3,) or not np.isfinite(u).all() or np.linalg.norm(u) < 1e-9:
                raise InputError(f"up {self.up} must be a non-zero 3-vector X,Y,Z")

    @classmethod
    def from_meta(cls, meta: dict) -> "ScanOptions":
        opts = meta.get("scan")
        if isinstance(opts, ScanOptions):
            return opts
        return cls(**opts) if isinstance(opts, dict) else cls()


# --------------------------------------------------------------------------- geometry

def quaternion_pose(viewpoint) -> np.ndarray:
    """4 x 4 sensor-to-cloud pose of a PCD ``VIEWPOINT tx ty tz qw qx qy qz``."""
    t = np.asarray(viewpoint[:3], dtype=np.float64)
    w, x, y, z = np.asarray(viewpoint[3:], dtype=np.float64) / np.linalg.norm(viewpoint[3:])
    pose = np.eye(4)
    pose[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    pose[:3, 3] = t
    return pose


def _mul(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``points (N, k) @ matrix (k, m)`` as k multiply-adds per output column: for the thin matrices here
    this beats BLAS, whose threads only contend on a busy machine. Column by column (1-D loops of N),
    not as ``(N, 1) * (m,)`` broadcasts, whose inner loops are m long: 3-4x faster, the same bits."""
    out = np.empty((len(points), matrix.shape[1]), dtype=np.result_type(points.dtype, matrix.dtype))
    for j in range(matrix.shape[1]):
        col = points[:, 0] * matrix[0, j]
        for i in range(1, matrix.shape[0]):
            col += points[:, i] * matrix[i, j]
        out[:, j] = col
    return out


def _rows(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``a[mask]`` for a boolean row mask (``a`` itself when it keeps every row): ``take`` on the kept
    indices, 4-5x faster than boolean indexing of an (N, k) array."""
    if mask.all():
        return a
    return a.take(np.flatnonzero(mask), axis=0)


def _col_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=0)`` of an (N, k) array, one column at a time (an axis-0 reduction of a thin array
    loops k elements at a time: 20x slower)."""
    return np.array([a[:, j].min() for j in range(a.shape[1])])


def _col_max(a: np.ndarray) -> np.ndarray:
    return np.array([a[:, j].max() for j in range(a.shape[1])])


def _shift(a: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``a + offset`` for an (N, k) array and a (k,) offset, one column at a time (the same bits)."""
    out = np.empty(a.shape, dtype=np.result_type(a.dtype, offset.dtype))
    for j in range(a.shape[1]):
        np.add(a[:, j], offset[j], out=out[:, j])
    return out


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


@dataclass(frozen=True)
class SupportPlane:
    """``normal`` (3,) unit, towards the workpiece; ``d``: ``h = normal . p + d``; ``sigma`` (m) its noise;
    ``backdrop``: no plane was found, this one is virtual (below the lowest point along ``up``)."""

    normal: np.ndarray
    d: float
    sigma: float
    backdrop: bool = False


def find_support_plane(points: np.ndarray, up: np.ndarray | None, max_height: float,
                       device: str | None) -> SupportPlane | None:
    """The plane the workpiece stands on, from an unorganized cloud ``points (N, 3)`` float64."""

    rng = np.random.default_rng(0)
    sample = points[rng.choice(len(points), size=min(len(points), RANSAC_SAMPLE), replace=False)]
    remaining = np.ones(len(sample), dtype=bool)
    planes = []
    for k in range(3 if up is not None else 1):  # without up the largest plane is the support: one fit
        if remaining.sum() < 0.05 * len(sample):
            break
        fit = fit_plane(sample[remaining], RansacParams(distance_threshold=0.005, max_iterations=500, seed=k),
                        device=device)
        if not fit.found or fit.n_inliers < 0.05 * len(sample):
            break
        planes.append((fit.n_inliers, np.asarray(fit.model, dtype=np.float64)))
        remaining[np.flatnonzero(remaining)[fit.inliers]] = False
    if up is not None:
        cos_tol = np.cos(np.deg2rad(UP_TOLERANCE_DEG))
        planes = [(n, p) for n, p in planes if abs(float(p[:3] @ up)) >= cos_tol]
    chosen = None
    for _, plane in sorted(planes, key=lambda t: -t[0]):
        plane = plane / np.linalg.norm(plane[:3])
        band = 0.005
        for _ in range(3):  # least squares on the inliers: the RANSAC band, then twice 3 sigma of the residuals
            h = _mul(sample, plane[:3, None])[:, 0] + plane[3]
            near = np.abs(h) < band
            if near.sum() < 50:
                break
            inl = _rows(sample, near)
            c = inl.mean(axis=0)
            q = inl - c
            n = np.linalg.eigh(q.T @ q)[1][:, 0]
            plane = np.r_[n, -n @ c]
            h = _mul(sample, plane[:3, None])[:, 0] + plane[3]
            band = max(3.0 * 1.4826 * float(np.median(np.abs(h[np.abs(h) < band]))), 6e-4)
        h = _mul(sample, plane[:3, None])[:, 0] + plane[3]
        sigma = max(1.4826 * float(np.median(np.abs(h[np.abs(h) < band]))), 2e-4)
        above, below = _sides(sample, h, plane[:3], max(4 * sigma, 0.003), max_height)
        if up is not None:
            if plane[:3] @ up < 0:
                plane, above, below = -plane, below, above
            if above < below:  # a plane the part hangs below is no support (e.g. a fixture's top)
                continue
        elif below > above:
            plane = -plane
        chosen = SupportPlane(plane[:3].copy(), float(plane[3]), sigma)
        break
    if chosen is None and up is not None:
        lowest = float(np.percentile(points @ up, 0.1))
        chosen = SupportPlane(up.copy(), -(lowest - BACKDROP_BELOW_M), 2e-4, backdrop=True)
    return chosen


def enclosed(cells: np.ndarray) -> np.ndarray:
    """Cells of a boolean grid with a true cell on all four sides (in their row and their column)."""
    inside = np.ones(cells.shape, dtype=bool)
    for axis in (0, 1):
        inside &= np.maximum.accumulate(cells, axis=axis)
        inside &= np.flip(np.maximum.accumulate(np.flip(cells, axis=axis), axis=axis), axis=axis)
    return inside


def _sides(sample: np.ndarray, h: np.ndarray, normal: np.ndarray, band: float,
           max_height: float) -> tuple[int, int]:
    """Points above and below the plane (``h`` in ``(band, max_height)``) over the plane's own extent.

    Over a table, sensors see what stands on it, and hardly anything under it
    (the top hides it); a floor or walls seen past its edges lie outside its
    extent (cells enclosed by its inlier cells on all four sides).
    """
    e1, e2 = _plane_basis(normal)
    ab = _mul(sample, np.stack([e1, e2], axis=1))
    cell = np.floor((ab - _col_min(ab)) / (2 * OBJECT_CELL_M)).astype(np.int64)
    shape = tuple(_col_max(cell) + 1)
    flat = cell[:, 0] * shape[1] + cell[:, 1]
    table = (np.bincount(flat[np.abs(h) < band], minlength=shape[0] * shape[1]) >= 2).reshape(shape)
    over = enclosed(table).reshape(-1)[flat]
    above = int((over & (h > band) & (h < max_height)).sum())
    below = int((over & (h < -band) & (h > -max_height)).sum())
    return above, below


def _label_cells(occ: np.ndarray, device: str | None) -> np.ndarray:
    """8-connected labels of a small boolean grid (-1 empty), ranked by size (the organized-components kernel)."""

    flat_cloud = np.zeros(occ.shape + (3,), dtype=np.float32)  # one depth everywhere: the mask alone decides
    return organized_components(flat_cloud, occ, OrganizedComponentParams(distance_threshold=1.0, connectivity=8),
                                device=device).labels


@dataclass(frozen=True)
class Candidate:
    """One workpiece candidate: its size in points, its rectangle on the plane (centre, axes, half sizes)."""

    members: int             # points over its object cells
    centre: np.ndarray        # (2,) plane coordinates
    axes: np.ndarray          # (2, 2) rows: main and cross axis in plane coordinates
    half: np.ndarray          # (2,) half sizes of the crop, m


def find_candidates(ab: np.ndarray, h: np.ndarray, max_height: float, max_gap: float,
                    table_band: float | None = None, device: str | None = None) -> list[Candidate]:
    """Workpiece candidates from the feet ``ab (N, 2)`` and heights ``h (N,)`` of all points, largest first.

    A 1 cm cell stands on the plane when the mean height of its points exceeds
    ``OBJECT_MIN_HEIGHT_M`` (tens of points per cell: the mean's noise is a few
    tenths of a millimetre, so a 4 mm plate stands out where single points,
    with 1-2 mm of noise each, would not). Cells joined across ``max_gap / 2``
    make one candidate, so both halves of a joint stay together. With
    ``table_band`` (m: points within it of the plane are table), a cell counts
    only when table cells lie on all four sides of it.
    """
    near = (h > -BACKDROP_BELOW_M) & (h < max_height)
    q, hq = _rows(ab, near), h[near]
    if len(q) < MIN_CANDIDATE_POINTS:
        return []
    lo = _col_min(q)
    join = int(np.ceil(0.5 * max_gap / OBJECT_CELL_M))
    cell = np.floor(_shift(q, -lo) / OBJECT_CELL_M).astype(np.int64) + join
    shape = tuple(_col_max(cell) + 1 + join)
    flat = cell[:, 0] * shape[1] + cell[:, 1]
    counts = np.bincount(flat, minlength=shape[0] * shape[1])
    mean_h = np.bincount(flat, hq, minlength=shape[0] * shape[1]) / np.maximum(counts, 1)
    occ = ((counts >= 5) & (mean_h > OBJECT_MIN_HEIGHT_M)).reshape(shape)
    if table_band is not None:
        # Only what stands ON the table: a cell with table cells on all four sides of it (in its
        # row and its column), not walls or shelves beyond the table's edge.
        on_table = np.abs(hq) < table_band
        table = (np.bincount(flat[on_table], minlength=shape[0] * shape[1]) >= 3).reshape(shape)
        occ &= enclosed(table)
    grown = occ.copy()
    for dx in range(-join, join + 1):
        for dy in range(-join, join + 1):
            grown |= np.roll(np.roll(occ, dx, axis=0), dy, axis=1)
    labels = _label_cells(grown, device)
    out = []
    cu, cv = np.nonzero(occ)
    cell_lab = labels[cu, cv]
    for lab in np.unique(cell_lab[cell_lab >= 0]):
        sel = cell_lab == lab
        w = counts.reshape(shape)[cu[sel], cv[sel]].astype(np.float64)
        if w.sum() < MIN_CANDIDATE_POINTS:
            continue
        centres = (np.stack([cu[sel], cv[sel]], axis=1) - join + 0.5) * OBJECT_CELL_M + lo
        c = (centres * w[:, None]).sum(axis=0) / w.sum()
        cov = ((centres - c).T * w) @ (centres - c) / w.sum()
        axes = np.linalg.eigh(cov)[1][:, ::-1].T          # rows: main axis, cross axis
        local = (centres - c) @ axes.T
        lo_l, hi_l = local.min(axis=0) - OBJECT_CELL_M / 2, local.max(axis=0) + OBJECT_CELL_M / 2
        centre = c + ((lo_l + hi_l) / 2) @ axes
        size = hi_l - lo_l
        area = float(sel.sum()) * OBJECT_CELL_M ** 2
        # margin m: (L + 2m)(W + 2m) = (1 + TABLE_SHARE) area
        s_, p_ = size.sum(), size.prod() - (1 + TABLE_SHARE) * area
        m = (-s_ + np.sqrt(max(s_ * s_ - 4 * p_, 0.0))) / 4.0
        m = float(np.clip(m, MIN_MARGIN_M, MAX_MARGIN_M))
        out.append(Candidate(int(w.sum()), centre, axes, size / 2 + m))
    out.sort(key=lambda c: -c.members)
    return out


@dataclass(frozen=True)
class VirtualView:
    """A virtual camera: ``camera_to_input`` 4 x 4, intrinsics, the organized cloud and its owners."""

    camera_to_input: np.ndarray
    intrinsics: CameraIntrinsics
    grid: np.ndarray          # (H, W, 3) float32, camera frame, NaN empty
    owner: np.ndarray         # (H * W,) int64 index into the input points, -1 none (empty or filled)
    filled: int
    pixel_m: float
    spacing_m: float


@dataclass(frozen=True)
class Crop:
    """The input points inside a candidate's rectangle (``index``) and the pixel their density asks for."""

    index: np.ndarray
    pixel_m: float
    spacing_m: float


def crop_points(plane: SupportPlane, cand: Candidate, ab: np.ndarray, h: np.ndarray,
                max_height: float) -> Crop | None:
    """Points of the rectangle of ``cand`` (feet ``ab``, heights ``h`` of all input points), and the pixel:
    ``sqrt(POINTS_PER_PIXEL / rho)``, ``rho`` the median points per m^2 over its 1 cm cells holding points
    (cells under a quarter of the 90th percentile are holes' and the border's, left out)."""
    local = _mul(_shift(ab, -cand.centre), cand.axes.T)
    inside = ((np.abs(local[:, 0]) <= cand.half[0]) & (np.abs(local[:, 1]) <= cand.half[1])
              & (h >= -BACKDROP_BELOW_M) & (h <= max_height))
    idx = np.flatnonzero(inside)
    if len(idx) < MIN_CANDIDATE_POINTS:
        return None
    shifted = _shift(local.take(idx, axis=0), cand.half)
    cells = np.floor(shifted / OBJECT_CELL_M).astype(np.int64)
    n_cells = np.floor(2 * cand.half / OBJECT_CELL_M).astype(np.int64) + 1
    per_cell = np.bincount(np.clip(cells[:, 0], 0, n_cells[0] - 1) * n_cells[1]
                           + np.clip(cells[:, 1], 0, n_cells[1] - 1))
    per_cell = per_cell[per_cell > 0]
    full = per_cell[per_cell >= 0.25 * np.percentile(per_cell, 90)]
    rho = float(np.median(full)) / OBJECT_CELL_M ** 2
    pixel = stripe_free_pixel(shifted, max(float(np.sqrt(POINTS_PER_PIXEL / rho)), 2e-4))
    return Crop(idx, pixel, float(1.0 / np.sqrt(rho)))


def stripe_holes(occupied: np.ndarray) -> int:
    """Empty pixels of an occupancy grid that one fill step leaves, with data on both sides in a row,
    a column or a diagonal at most 4 px apart: the holes of scan-line stripes 2-4 px wide."""
    h, w = occupied.shape
    p = np.pad(occupied, 3)
    holes = np.zeros(occupied.shape, dtype=bool)
    single = np.zeros(occupied.shape, dtype=bool)
    for dv, du in ((0, 1), (1, 0), (1, 1), (1, -1)):
        def at(k: int) -> np.ndarray:
            return p[3 + k * dv:3 + k * dv + h, 3 + k * du:3 + k * du + w]
        single |= at(-1) & at(1)
        holes |= (at(-1) | at(-2)) & (at(1) | at(2)) | (at(-1) | at(-2) | at(-3)) & at(2) | at(-2) & at(3)
    return int((~occupied & ~single & holes).sum())


def stripe_free_pixel(local: np.ndarray, pixel: float) -> float:
    """The pixel (m), grown by ``PIXEL_GROWTH`` (at most ``PIXEL_STEPS`` times) while the points ``local``
    (N, 2), binned at it, leave more than ``MAX_STRIPE_HOLES`` of their occupied pixels' count in stripe
    holes a single fill does not close: a scan whose lines lie farther apart than its points along them
    gets pixels as wide as its line spacing, so a part is not cut into strips. Growth stops (keeping
    the best pixel so far) when it does not shrink that share: the holes are then a joint's gap or an
    outline, which a coarser pixel would only narrow, not stripes."""
    best, best_share = pixel, np.inf
    for _ in range(PIXEL_STEPS + 1):
        cells = np.floor(local / pixel).astype(np.int64)
        shape = tuple(_col_max(cells) + 1)
        occupied = np.zeros(shape, dtype=bool)
        occupied[cells[:, 0], cells[:, 1]] = True
        share = stripe_holes(occupied) / max(int(occupied.sum()), 1)
        if share >= best_share:  # growing does not close them: a gap or an outline, not stripes
            break
        best, best_share = pixel, share
        if share <= MAX_STRIPE_HOLES:
            break
        pixel *= PIXEL_GROWTH
    return best


def support_view(points: np.ndarray, plane: SupportPlane, cand: Candidate, crop: Crop, e1: np.ndarray,
                 e2: np.ndarray, tilt_deg: float = 0.0, cropped: np.ndarray | None = None,
                 device: str | None = "cpu") -> VirtualView | None:
    """The virtual camera over ``cand`` and the organized cloud of its ``crop`` of ``points``
    (``cropped``: ``points[crop.index]`` when the caller has it, for the views of one candidate).
    The image is the first surface of the points (:mod:`weldseam.kernels.zbuffer`) with its
    one-pixel holes filled where the two sides have about one depth (``max(3 px, 3 mm)``).

    The camera looks at the rectangle's centre on the plane from ``VIRTUAL_HEIGHT_M``
    away, down the normal turned by ``tilt_deg`` about the candidate's main axis
    (0: straight down; x along the main axis, z = -n, y = z x x).
    """
    n = plane.normal
    idx, pixel, spacing = crop.index, crop.pixel_m, crop.spacing_m
    x_axis = cand.axes[0, 0] * e1 + cand.axes[0, 1] * e2
    t = np.deg2rad(tilt_deg)
    z_axis = -n * np.cos(t) + np.cross(x_axis, -n) * np.sin(t)
    y_axis = np.cross(z_axis, x_axis)
    foot = cand.centre[0] * e1 + cand.centre[1] * e2 - plane.d * n
    origin = foot - VIRTUAL_HEIGHT_M * z_axis
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x_axis, y_axis, z_axis, origin
    cropped = points.take(idx, axis=0) if cropped is None else cropped
    q = _mul(_shift(cropped, -origin).astype(np.float32), pose[:3, :3].astype(np.float32))
    good = q[:, 2] > 1e-3
    q, idx = _rows(q, good), idx[good]
    a, b = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    # The image spans the points and the rectangle's corners on the plane (where a backdrop has no points).
    signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.float64)
    corners_ab = cand.centre + (signs * cand.half) @ cand.axes
    corners = corners_ab[:, :1] * e1 + corners_ab[:, 1:] * e2 - plane.d * n
    qc = (corners - origin) @ pose[:3, :3]
    qc = qc[qc[:, 2] > 1e-3]
    a = np.concatenate([a, qc[:, 0] / qc[:, 2]])
    b = np.concatenate([b, qc[:, 1] / qc[:, 2]])
    (a0, a1), (b0, b1) = (a.min(), a.max()), (b.min(), b.max())
    f = VIRTUAL_HEIGHT_M / pixel
    if (a1 - a0) * (b1 - b0) * f * f > MAX_PIXELS:
        f = float(np.sqrt(MAX_PIXELS / ((a1 - a0) * (b1 - b0))))
        pixel = VIRTUAL_HEIGHT_M / f
    w, hgt = int(np.ceil((a1 - a0) * f)) + 3, int(np.ceil((b1 - b0) * f)) + 3
    intr = CameraIntrinsics(width=w, height=hgt, fx=f, fy=f, cx=float(-a0 * f + 1.0), cy=float(-b0 * f + 1.0))
    views = zbuffer(device)
    grid, owner = views(q, idx, intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy,
                        max(SURFACE_SIGMAS * plane.sigma, SURFACE_PIXELS * pixel))
    grid, filled = views.fill_single_holes(grid, max(3.0 * pixel, 0.003))
    if plane.backdrop:  # empty pixels see the virtual plane h = 0 along their rays
        vv, uu = np.nonzero(~np.isfinite(grid[..., 2]))
        rays = np.stack([(uu - intr.cx) / f, (vv - intr.cy) / f, np.ones(len(uu))], axis=1)
        n_cam = pose[:3, :3].T @ n
        along = rays @ n_cam
        reach = float(n @ (foot - origin))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = reach / along
        hit = np.isfinite(s) & (s > 0)
        grid[vv[hit], uu[hit]] = (rays[hit] * s[hit, None]).astype(np.float32)
    return VirtualView(pose, intr, grid, owner, filled, float(pixel), float(spacing))


# --------------------------------------------------------------------------- the route

def _to_input(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ pose[:3, :3].T + pose[:3, 3] if len(p) else np.zeros((0, 3))


def _map_back(result: SeamResult, view: VirtualView, points: np.ndarray, device: str | None) -> SeamResult:
    """In place, into the input frame: seam points -> the input points owning their pixels (``seam_index``
    in ``debug``), path and torch directions through the camera pose."""

    if not result.ok:
        return result
    flat = view.grid.reshape(-1, 3)
    owner = np.zeros(0, dtype=np.int64)
    if len(result.seam_points):
        sp = result.seam_points.astype(np.float32)
        # A seam point is a pixel's own point: its pixel is where it projects (the mean of points in
        # a pixel's frustum stays in it). Where that pixel holds another point (rounding at a pixel's
        # border), the nearest pixel point within 0.1 mm, as for every point before (a hash grid
        # over all of the view's pixels, ~10 ms a view).
        k = view.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(sp[:, 0] * (k.fx / sp[:, 2]) + k.cx)
            v = np.rint(sp[:, 1] * (k.fy / sp[:, 2]) + k.cy)
        inside = (sp[:, 2] > 0) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
        at = np.where(inside, v, 0).astype(np.int64) * k.width + np.where(inside, u, 0).astype(np.int64)
        same = inside & (flat[at] == sp).all(axis=1)
        owner = np.where(same, view.owner[at], -1)
        miss = np.flatnonzero(~same)
        if len(miss):
            pix = np.flatnonzero(np.isfinite(flat[:, 2]))
            _, i = nearest_neighbor(sp[miss], flat[pix], 1e-4, device=device)
            owner[miss] = np.where(i >= 0, view.owner[pix[np.maximum(i, 0)]], -1)
    real = owner >= 0
    result.seam_side = result.seam_side[real]
    result.seam_points = points[owner[real]].astype(np.float64)
    result.debug["seam_index"] = owner[real]
    result.path = _to_input(view.camera_to_input, result.path)
    if len(result.torch_dir):
        result.torch_dir = result.torch_dir @ view.camera_to_input[:3, :3].T
    return result


def _to_camera(pose: np.ndarray, p: np.ndarray) -> np.ndarray:
    return (p - pose[:3, 3]) @ pose[:3, :3] if len(p) else np.zeros((0, 3))


def _run(frame_points: np.ndarray, intr: CameraIntrinsics, meta, organized, plane: np.ndarray | None = None,
         contact: bool = True) -> SeamResult:
    """The organized pipeline on a virtual view: ``plane`` (camera frame) is the support plane it was
    built over (no RANSAC search for it again); ``contact`` False skips the contact-line stage (its
    result would not count); ``virtual`` says its pixels are a merged cloud's, not a sensor's (no
    sensor specks to drop: a line scan's stripes are small pieces of the object itself)."""
    extra = {"contact": contact, "virtual": True} | ({} if plane is None else {"support_plane": plane})
    return organized(Frame(points=frame_points, intrinsics=intr, meta=extra, **meta))


def _workpiece_summary(result: SeamResult, centre: np.ndarray, n_points: int, half: np.ndarray) -> dict:
    out: dict[str, Any] = {"status": result.status, "centre": np.round(centre, 5).tolist(),
                           "extent_m": np.round(2 * half, 4).tolist(), "object_points": int(n_points)}
    if result.ok:
        out |= {"length_m": round(result.length_m, 5), "joint": result.joint,
                "gap_m": None if not np.isfinite(result.gap_m) else round(result.gap_m, 5),
                "n_seam_points": int(len(result.seam_points)), "path": np.round(result.path, 6).tolist()}
    else:
        out["reason"] = result.reason
    return out


def _agrees(path: np.ndarray, reference: np.ndarray, device: str | None) -> bool:
    """A view's path meets the reference path: at least ``AGREE_SAMPLES`` of its 1 mm samples lie
    within ``AGREE_DISTANCE_M`` of it (the same joint seen from another side)."""

    if len(path) < AGREE_SAMPLES or len(reference) < 2:
        return False
    d, _ = nearest_neighbor(path.astype(np.float32), reference.astype(np.float32), AGREE_DISTANCE_M, device=device)
    return int(np.isfinite(d).sum()) >= AGREE_SAMPLES


def _extension(path: np.ndarray, torch: np.ndarray, reference: np.ndarray, device: str | None
               ) -> tuple[tuple[np.ndarray, np.ndarray] | None, tuple[np.ndarray, np.ndarray] | None]:
    """Where ``path`` (another view's, of the same joint) runs on past either end of ``reference``:
    ``(before, after)``, each ``(samples, torch directions)`` or None, ``before`` ordered towards
    ``reference[0]`` and ``after`` away from ``reference[-1]``.

    The path's samples within ``AGREE_DISTANCE_M`` of the reference are its overlap; a stretch
    beyond the overlap's first or last sample continues the reference when that overlap end
    lies within ``EXTEND_JOIN_M`` of the reference's own end (not a branch off its middle),
    less its last ``EXTEND_TRIM_M`` (scan seeds 1000-1009: the side views' path ends are
    5-10 mm off; with the rest of their continuations the path RMS moves by -0.1 to +0.65 mm).
    """
    d, _ = nearest_neighbor(path.astype(np.float32), reference.astype(np.float32), AGREE_DISTANCE_M,
                            device=device)
    over = np.flatnonzero(np.isfinite(d))
    if len(over) < AGREE_SAMPLES:
        return None, None
    spacing = float(np.median(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    trim = int(round(EXTEND_TRIM_M / max(spacing, 1e-6)))
    out: list[tuple[np.ndarray, np.ndarray] | None] = [None, None]
    for end, ref_end in ((0, reference[0]), (1, reference[-1])):
        for first in (True, False):  # the path may run either way along the reference
            i = int(over[0] if first else over[-1])
            if np.linalg.norm(path[i] - ref_end) > EXTEND_JOIN_M:
                continue
            # Every sample before the first overlap sample (after the last) lies beyond reach of
            # the reference: the stretch, ordered away from the overlap.
            away = np.arange(i - 1, -1, -1) if first else np.arange(i + 1, len(path))
            # A path's own end is its least certain stretch (the view sees the surface there at
            # grazing incidence): the continuation stops short of it.
            away = away[:max(0, len(away) - trim)]
            if len(away) < EXTEND_MIN_SAMPLES:
                continue
            run = away[::-1] if end == 0 else away  # before the start: ordered towards it
            if out[end] is None or len(run) > len(out[end][0]):
                out[end] = (path[run], torch[run])
    return out[0], out[1]


def _extend_path(best: SeamResult, others: list[SeamResult], device: str | None) -> bool:
    """Lengthen the chosen view's path (and torch directions) with the longest stretch another
    fused view saw past each of its ends: a loop seam's flanks that the view from above misses.
    True when the path changed."""
    if len(best.path) < 2 or not others:
        return False
    before, after = None, None
    for other in others:
        if len(other.path) < 2 or len(other.torch_dir) != len(other.path):
            continue
        b, a = _extension(other.path, other.torch_dir, best.path, device)
        if b is not None and (before is None or len(b[0]) > len(before[0])):
            before = b
        if a is not None and (after is None or len(a[0]) > len(after[0])):
            after = a
    if before is None and after is None:
        return False
    parts = [x for x in (before, (best.path, best.torch_dir), after) if x is not None]
    path = np.concatenate([p for p, _ in parts])
    torch = np.concatenate([t for _, t in parts])
    best.path, best.torch_dir = path, torch
    best.length_m = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return True


def _image_coords(view: VirtualView, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``p (n, 3)`` of the input frame in ``view``'s camera frame ``q (n, 3)`` and their
    image coordinates ``u, v (n,)`` (float pixels; NaN or inf behind the camera's plane)."""
    q = _to_camera(view.camera_to_input, p)
    k = view.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        return q, k.fx * q[:, 0] / q[:, 2] + k.cx, k.fy * q[:, 1] / q[:, 2] + k.cy


def _consistent(other: SeamResult, chosen: SeamResult, view: VirtualView, device: str | None) -> np.ndarray:
    """Mask of ``other``'s seam points (input frame) to keep beside those of ``chosen`` (seen by ``view``).

    Where the chosen path runs (within ``COVERED_M`` + gap / 2 of it), only the
    points within the seam's reach of it (gap / 2 + max(2 mm, 1 px)); beyond it,
    only points the chosen view could not see (hidden behind the surface it saw,
    or outside its image): the flanks of a loop seam, not a false rim on a
    surface the chosen view saw whole and found no seam on.
    """

    pts = other.seam_points
    if other is chosen or not len(pts):
        return np.ones(len(pts), dtype=bool)
    half_gap = 0.5 * (chosen.gap_m if np.isfinite(chosen.gap_m) else 0.0)
    d, _ = nearest_neighbor(pts.astype(np.float32), chosen.path.astype(np.float32), COVERED_M + half_gap,
                            device=device)
    near = d <= half_gap + max(0.002, view.pixel_m)
    q, u, v = _image_coords(view, pts)
    k = view.intrinsics
    u, v = np.rint(u), np.rint(v)
    inside = (q[:, 2] > 0) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    seen_z = np.full(len(pts), np.nan)
    seen_z[inside] = view.grid[v[inside].astype(int), u[inside].astype(int), 2]
    with np.errstate(invalid="ignore"):
        hidden = ~inside | (seen_z < q[:, 2] - max(0.003, 2.0 * view.pixel_m))
    return near | (~np.isfinite(d) & hidden)


def contradicted_share(path: np.ndarray, gap: float, top: VirtualView, sigma: float) -> tuple[float, float]:
    """How much of a side view's gap seam the view from above saw as unbroken surface:
    ``(seen, contradicted)``, shares of the path's samples.

    ``path (K, 3)`` in the input frame, ``gap`` (m) the side view's gap, ``top`` the same
    candidate's view from above, ``sigma`` the support plane's noise (m). A sample is *seen*
    from above when it projects into the top image onto a pixel that owns an input point and
    lies no more than ``gap + 2 px`` in front of it (farther in front, the top view saw
    something else over it). A gap, seen from any side, breaks the surface across it: a pixel
    with no point of its own (seen through, or a hole the fill closed) or a step on the line
    of pixels across the path, out to ``TOP_REACH_PX`` beyond half the gap either side: the
    median depth inside the gap off the sides' mean, or one side's off the other's, by more
    than ``TOP_STEP_SIGMAS sigma`` (a rim over the table seen through the gap steps by the
    part's height, a rim hidden under the other by the gap). A seen sample with neither is
    *contradicted*: from above the surface runs on unbroken where the side view put a gap.
    """
    h, w = top.grid.shape[:2]
    if len(path) < 3:
        return 0.0, 0.0
    q, u, v = _image_coords(top, path)
    tu, tv = np.gradient(u), np.gradient(v)
    norm = np.hypot(tu, tv)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu, nv = -tv / norm, tu / norm  # across the path, in the image
    reach = int(np.ceil(0.5 * gap / top.pixel_m)) + TOP_REACH_PX
    s = np.arange(-reach, reach + 1, dtype=np.float64)
    uu = np.rint(u[:, None] + s[None] * nu[:, None])
    vv = np.rint(v[:, None] + s[None] * nv[:, None])
    inside = ((q[:, 2] > 0) & np.isfinite(norm) & (norm > 0)
              & ((uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)).all(axis=1))
    uu = np.where(inside[:, None], uu, 0).astype(np.int64)
    vv = np.where(inside[:, None], vv, 0).astype(np.int64)
    z = top.grid[vv, uu, 2].astype(np.float64)
    owned = top.owner.reshape(h, w)[vv, uu] >= 0
    # Inside the gap (half a pixel within its rims) and beyond it, on either side.
    half = 0.5 * gap / top.pixel_m
    inner = np.abs(s) <= max(half - 0.5, 0.0)
    left, right = s < -(half + 0.5), s > half + 0.5
    with np.errstate(invalid="ignore"):
        seen = inside & owned[:, reach] & (z[:, reach] >= q[:, 2] - gap - 2.0 * top.pixel_m)
        z_in = np.median(z[:, inner], axis=1)
        z_left, z_right = np.median(z[:, left], axis=1), np.median(z[:, right], axis=1)
        level = TOP_STEP_SIGMAS * sigma
        # Seen through (the inside deeper than the sides) or one rim hidden under the other (the
        # sides a step apart): broken. Medians over a few pixels each, against the points' noise.
        stepped = (np.abs(z_in - 0.5 * (z_left + z_right)) > level) | (np.abs(z_left - z_right) > level)
    broken = ~owned.all(axis=1) | stepped
    return float(seen.mean()), float((seen & ~broken).mean())


def _contradicted_from_above(t, tops: dict, sigma: float) -> bool:
    """Whether the view from above of candidate ``t[0]`` contradicts the gap seam ``t[2]`` that a
    side view (tilt ``t[1]``) found: seen from above along at least ``MIN_TOP_SEEN`` of its path,
    and there unbroken along at least ``MAX_TOP_CONTRADICTED`` of what was seen."""
    k, tilt, result = t[0], t[1], t[2]
    if tilt == 0.0 or not result.gap_m > 0 or k not in tops:
        return False
    seen, contradicted = contradicted_share(result.path, result.gap_m, tops[k], sigma)
    return seen >= MIN_TOP_SEEN and contradicted >= MAX_TOP_CONTRADICTED * seen


def _same_gap(other: SeamResult, chosen: SeamResult) -> bool:
    """Whether ``other`` (another view's seam on the same candidate) is a gap seam of the chosen
    one's kind whose gap is the same within ``SAME_GAP_RATIO``: the same joint, seen where the
    chosen view does not see it (the far flank of a loop seam), when the two paths do not meet."""
    if not (chosen.gap_m > 0 and other.gap_m > 0) or other.joint != chosen.joint:
        return False
    ratio = other.gap_m / chosen.gap_m
    return 1.0 / SAME_GAP_RATIO <= ratio <= SAME_GAP_RATIO


def _groove_line(result: SeamResult) -> bool:
    """A tight butt's contact line: a "butt" with no gap seen (``_rank`` counts it as a butt)."""
    return result.joint == "butt" and not result.gap_m > 0


def _rank(result: SeamResult) -> tuple[int, float]:
    # A seam across a gap beats a contact line (the organized pipeline tries contact lines only
    # when no two parts face each other); then the longer seam, its length weighed by the
    # confidence in it: of two views' laps, one 0.21 m long at 0.67 ran 15 mm off the joint,
    # the other, 0.17 m at 0.97, on it (scan seed 1004).
    return (int(result.joint == "butt"), result.length_m * (result.confidence or 0.0))


def extract_support_plane(points: np.ndarray, options: ScanOptions, params, device: str | None, timer,
                          meta: dict, organized) -> ScanResult:
    """``organized(frame) -> SeamResult``: the organized pipeline, run on each virtual view."""
    max_height = params.table.max_object_height
    up = None if options.up is None else np.asarray(options.up, float) / np.linalg.norm(options.up)
    plane = find_support_plane(points, up, max_height, device)
    timer.lap("scan_plane")
    view_info: dict[str, Any] = {"kind": "support_plane", "output_frame": options.output_frame,
                                 "up_source": "option" if up is not None else "support_plane"}

    def fail(reason: str) -> ScanResult:
        return ScanResult("no_seam", reason, timings_ms=timer.total(), view=view_info, **meta)

    if plane is None:
        return fail("no support plane (table) in the scan; pass --up X,Y,Z if the part is held without one")
    n = plane.normal
    view_info |= {"support_plane": np.round(np.r_[n, plane.d], 6).tolist(), "up": np.round(n, 6).tolist(),
                  "backdrop": plane.backdrop, "plane_sigma_m": round(plane.sigma, 6)}
    e1, e2 = _plane_basis(n)
    hab = _mul(points, np.stack([n, e1, e2], axis=1))
    h, ab = hab[:, 0] + plane.d, hab[:, 1:]
    band = None if plane.backdrop else max(3.0 * plane.sigma, 0.002)
    cands = find_candidates(ab, h, max_height, params.interface.max_gap, band, device)[:MAX_CANDIDATES]
    timer.lap("scan_candidates")
    if not cands:
        return fail("nothing stands on the support plane")

    crops: dict[int, Crop | None] = {}
    cropped: dict[int, np.ndarray] = {}

    def look(k: int, tilt: float) -> tuple[SeamResult, VirtualView] | None:
        if k not in crops:
            crops[k] = crop_points(plane, cands[k], ab, h, max_height)
            if crops[k] is not None:  # the crop's points, gathered once for all views of the candidate
                cropped[k] = points.take(crops[k].index, axis=0)
        view = None if crops[k] is None else support_view(points, plane, cands[k], crops[k], e1, e2, tilt,
                                                          cropped[k], device)
        timer.lap("organize")
        if view is None:
            return None
        # The plane in the virtual camera's frame: h = n . (R q + t) + d.
        r_cam, t_cam = view.camera_to_input[:3, :3], view.camera_to_input[:3, 3]
        plane_cam = np.r_[r_cam.T @ n, n @ t_cam + plane.d]
        # A contact line (no gap) counts only on the largest candidate: elsewhere it is not looked for.
        r = _run(view.grid, view.intrinsics, meta, organized, None if plane.backdrop else plane_cam, contact=k == 0)
        timer.lap("organized_pipeline")
        for key, v in r.timings_ms.items():
            timer.ms[f"organized.{key}"] = timer.ms.get(f"organized.{key}", 0.0) + v
        _map_back(r, view, points, device)
        timer.lap("map_back")
        return r, view

    # Every candidate from straight above; the joint's flanks from both sides of the chosen one
    # (or, when no candidate shows a seam from above, of every candidate).
    top = [(k, look(k, 0.0)) for k in range(len(cands))]
    top = [(k, t) for k, t in top if t is not None]
    if not top:
        return fail("nothing stands on the support plane")
    seen: list[tuple[int, float, SeamResult, VirtualView]] = [(k, 0.0, r, v) for k, (r, v) in top]
    # As the organized pipeline does within one view, a contact line (no gap) counts only on the
    # largest object: a crease on clutter is no joint.
    def usable(t) -> bool:
        return t[2].ok and (t[0] == 0 or t[2].joint == "butt")

    found = [t for t in seen if usable(t)]
    side_of = [max(found, key=lambda t: _rank(t[2]))[0]] if found else [k for k, _ in top]
    view_info["side_views_of"] = side_of
    if options.side_views and SIDE_TILT_DEG > 0:
        for k in side_of:
            for tilt in (SIDE_TILT_DEG, -SIDE_TILT_DEG):
                t = look(k, tilt)
                if t is not None:
                    seen.append((k, tilt, t[0], t[1]))
    found = [t for t in seen if usable(t)]
    # A side view's gap where the view from above saw the surface run on unbroken is no gap (scan
    # seeds 1000-1039: a T joint's side view put a "butt" 219 mm off the joint; no other result
    # changed).
    tops = {t[0]: t[3] for t in seen if t[1] == 0.0}
    found = [t for t in found if not _contradicted_from_above(t, tops, plane.sigma)]
    # A groove line (a tight butt's: no gap seen) only where no view shows anything else: seen from
    # above, a gap that the side views see open can leave a line of slit pixels too.
    found = [t for t in found if not _groove_line(t[2])] or found
    if found:
        k_best, tilt_best, best, view = max(found, key=lambda t: (t[1] == 0.0,) + _rank(t[2]))
        if tilt_best != 0.0 or not any(t[0] == k_best and t[1] == 0.0 and t[2].ok for t in seen):
            k_best, tilt_best, best, view = max(found, key=lambda t: _rank(t[2]))
        # Seam points: those of every view of the same candidate whose path meets the chosen one, or
        # that saw the same joint elsewhere (a loop seam's far flank, which the chosen view cannot
        # see: `_consistent` keeps only its points hidden from the chosen view).
        fused = [t for t in found if t[0] == k_best and (t[2] is best or _agrees(t[2].path, best.path, device)
                                                       or _same_gap(t[2], best))]
        keep = [_consistent(t[2], best, view, device) for t in fused]
        index = np.concatenate([t[2].debug["seam_index"][m] for t, m in zip(fused, keep)])
        side = np.concatenate([t[2].seam_side[m] for t, m in zip(fused, keep)])
        index, first = np.unique(index, return_index=True)
        best.seam_points = points[index].astype(np.float64)
        best.seam_side = side[first]
        view_info["views_fused"] = [t[1] for t in fused]
        view_info["path_extended"] = _extend_path(best, [t[2] for t in fused if t[2] is not best], device)
    else:
        k_best, tilt_best, best, view = seen[0]
        view_info["views_fused"] = []
    summaries = []
    for k, cand in enumerate(cands):
        tries = [t for t in seen if t[0] == k]
        if not tries:
            continue
        ok = [t for t in tries if usable(t)]
        rr = best if k == k_best else (max(ok, key=lambda t: _rank(t[2]))[2] if ok else tries[0][2])
        centre = cand.centre[0] * e1 + cand.centre[1] * e2 - plane.d * n
        summaries.append((rr, centre, cand))
    pose = view.camera_to_input
    if options.output_frame == "camera":
        best.seam_points = _to_camera(pose, best.seam_points)
        best.path = _to_camera(pose, best.path)
        best.torch_dir = best.torch_dir @ pose[:3, :3] if len(best.torch_dir) else best.torch_dir
    workpieces = []
    for rr, centre, cand in summaries:
        if options.output_frame == "camera":
            centre = _to_camera(pose, centre[None])[0]
        s = _workpiece_summary(rr, centre, cand.members, cand.half)
        if options.output_frame == "camera" and rr.ok and rr is not best:
            s["path"] = np.round(_to_camera(pose, rr.path), 6).tolist()
        s["selected"] = rr is best
        workpieces.append(s)
    view_info |= {"camera_to_input": np.round(pose, 6).tolist(), "tilt_deg": tilt_best,
                  "intrinsics": view.intrinsics.to_dict(), "pixel_m": round(view.pixel_m, 6),
                  "point_spacing_m": round(view.spacing_m, 6), "filled_pixels": view.filled,
                  "candidates": len(cands)}
    best.debug.pop("seam_index", None)
    out = ScanResult(best.status, best.reason, seam_points=best.seam_points, seam_side=best.seam_side,
                     path=best.path, torch_dir=best.torch_dir, length_m=best.length_m, gap_m=best.gap_m,
                     joint=best.joint, confidence=best.confidence, timings_ms=timer.total(), debug=best.debug,
                     view=view_info,
                     workpieces=workpieces, **meta)
    # The result is in the scan's own frame (a robot base, a world), not a camera's.
    out.frame_id = "virtual_camera" if options.output_frame == "camera" else "world"
    return out
