"""Beyond the paper, step 9: a seam with no gap to see (tight gaps, touching parts).

When no two objects face each other across a gap, the halves lie in one
object. Their joint still leaves marks on the surface, inside the object's
outline (its own silhouette does not count):

- concave creases: high-curvature edges across which the normals converge, where
  touching parts meet (fillet and lap joints);
- depth jumps inside the object: one half's rim stepping down to the other;
- groove marks (``_groove``): lines of pixels behind their local surface (a
  tight gap, a crease, the foot of a lap's step), when the caller found them.

The seam is the longest curve these marks form: the same principal-curve fit
as the weld path, required to be long and densely marked along its length.
Seam points are the object's points within a small margin of it, and each path sample's
nearest point within twice that (``SeamExtractor._contact``: a concave corner the sensor rounds
leaves no point on a line snapped to its faces' corner).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from weldseam.cloud.pixels import erode
from weldseam.kernels import nearest_neighbor, radius_count
from weldseam.seam._groove import (MAD_TO_SIGMA, FootMarks, GrooveMarks, _robust_plane, foot_marks, groove_strength,
                                   trim_ends)
from weldseam.seam._confidence import contact_confidence
from weldseam.seam._path import across_line, fit_path

MAX_TURN_DEG = 90.0  # a contact line's curve is cut where it turns this much within 3 px either side
MIN_LINE_MARKS = 10  # marks a candidate line needs at least
MIN_MARKED = 0.6     # fraction of the curve's length with marks within 3 px
MIN_MARKS_PER_PIXEL = 0.8
MIN_BALANCE = 0.2    # the smaller side of the object holds at least this fraction
CREASE_DEG = 30.0     # sides bending by this much meet in a crease (a T, a corner fillet)
FLAT_SIDES_DEG = 15.0  # surfaces either side of a tight gap or a lap's step are this parallel at most


def _balance(obj: np.ndarray, path: np.ndarray, normals: np.ndarray, device: str | None) -> float:
    """Fraction of the object's points on the smaller side of the curve (in the surface)."""
    _, k = nearest_neighbor(obj, path, 1.0, device=device)
    ok = k >= 0
    t = np.gradient(path, axis=0)[k[ok]]
    n = np.nan_to_num(normals[ok])
    side = np.sign(((obj[ok] - path[k[ok]]) * np.cross(t, n)).sum(1))
    if len(side) == 0:
        return 0.0
    pos = float((side > 0).mean())
    return min(pos, 1.0 - pos)


def _split_sides(obj: np.ndarray, normals: np.ndarray, path: np.ndarray, footprint: float,
                 device: str | None, band: tuple[float, float]) -> tuple | None:
    """``(points, normals, side)`` of the object's points ``band`` px from the line, ``side``
    True where ``(p - P_k) . (t_k x n_p) > 0``; None when fewer than 20 are in the band.

    Only points beside the line: those whose nearest path sample is one of its ends lie around
    the end, where the sign of the side means nothing (past a lap's upper plate the lower plate
    goes on, on both sides of the line's extension)."""
    d, k = nearest_neighbor(obj, path, band[1] * footprint, device=device)
    ok = (np.isfinite(d) & (d >= band[0] * footprint) & np.isfinite(normals).all(1)
          & (k > 0) & (k < len(path) - 1))
    if ok.sum() < 20:
        return None
    p, n, kk = obj[ok], normals[ok], k[ok]
    t = np.gradient(path, axis=0)[kk]
    return p, n, ((p - path[kk]) * np.cross(t, n)).sum(1) > 0


class Sides(NamedTuple):
    """The surfaces either side of a line (:func:`_two_surfaces`); NaN where not seen."""

    angle: float        # deg between the sides' mean normals
    step: float         # m, side B's median distance to side A's robust plane
    lap_step: float     # m, one side's median distance to the plane that fits the other best
    plane_angle: float  # deg between the sides' robust planes


def _two_surfaces(obj: np.ndarray, normals: np.ndarray, path: np.ndarray, footprint: float,
                  device: str | None, band: tuple[float, float] = (2.0, 8.0)) -> Sides:
    """The surfaces either side of the line.

    Sides are the object's points ``band`` (2-8) px from the line (the crease itself left out), split by
    the sign of ``(p - P_k) . (t_k x n_p)``. A crease between two parts bends (fillet, T) or
    steps (lap); a line drawn across one smooth surface does neither. ``step`` is side B's
    median distance to side A's robust plane; ``lap_step`` the median distance of either side's
    points to the other side's plane, from the plane that fits its own side best: where a lap's
    upper plate ends short of the lower one, a stretch of the line may have lower plate on both
    sides, whose points tilt that side's plane; extrapolated across the band, the other side's
    distance to it moves (6.4 mm plates read as 1 mm), a clean plane's does not. (Between flush
    plates, which both fit alike, that choice is a toss between two noisy extrapolations: the
    flush test keeps ``step``.) The planes' angle rests on positions, which no normal's window
    smooths over the step. All NaN when either side has too few points to tell."""
    nothing = Sides(float("nan"), float("nan"), float("nan"), float("nan"))
    split = _split_sides(obj, normals, path, footprint, device, band)
    # Too few points either side: nothing is known of the surfaces (NaN), which is no evidence
    # of flat, flush sides (a line along the object's own rim has a surface on one side only).
    if split is None:
        return nothing
    p, n, side = split
    if side.sum() < 10 or (~side).sum() < 10:
        return nothing
    mean_a, mean_b = n[side].mean(0), n[~side].mean(0)
    cos = float(mean_a @ mean_b / max(np.linalg.norm(mean_a) * np.linalg.norm(mean_b), 1e-12))
    # Per side: its own spread about its plane, the other side's distance to it, its normal.
    fits = []
    for own, other in ((p[side], p[~side]), (p[~side], p[side])):
        c, nrm = _robust_plane(own)
        fits.append((float(np.median(np.abs((own - c) @ nrm))), float(np.abs(np.median((other - c) @ nrm))), nrm))
    (_, step_b_to_a, n_a), (_, _, n_b) = fits
    lap_step = min(fits, key=lambda f: f[:2])[1]
    plane_angle = float(np.degrees(np.arccos(np.clip(abs(float(n_a @ n_b)), 0.0, 1.0))))
    return Sides(float(np.degrees(np.arccos(np.clip(abs(cos), -1.0, 1.0)))), step_b_to_a, lap_step, plane_angle)


def workpiece_object(flat: np.ndarray, objects: list[np.ndarray]) -> np.ndarray | None:
    """The object the seam is looked for on: of the six largest, the one of largest extent.

    The camera is set up to see the workpiece; clutter is tools, fixtures, offcuts, and a
    crease or a step on one is no reason to weld there."""
    # Every 8th point: an extent to a few millimetres, at an eighth of the gathering.
    extents = [float(np.linalg.norm(np.ptp(flat[o[::8]], axis=0))) if len(o) >= 8 else 0.0 for o in objects[:6]]
    if not extents:
        return None
    return objects[int(np.argmax(extents))]


def _on_surface(points: np.ndarray, idx: np.ndarray, groove: GrooveMarks) -> np.ndarray:
    """Points of pixels ``idx`` moved along their rays onto their local plane (a pixel that sees
    into a tight gap lies below the surface the seam is drawn on)."""
    p = points[idx].astype(np.float64)
    e = groove.residual.reshape(-1)[idx].astype(np.float64)
    n = groove.normal.reshape(-1, 3)[idx].astype(np.float64)
    np_ = (n * p).sum(1)
    ok = np.isfinite(e) & np.isfinite(np_) & (np_ < -1e-9)
    scale = np.ones(len(p))
    scale[ok] = 1.0 + e[ok] / np_[ok]
    return p * scale[:, None]


def _path_pixels(path: np.ndarray, focal_xy: tuple[float, float, float, float], footprint: float,
                 spacing: float, every: bool = False) -> np.ndarray:
    """The path's image samples (row, col), about one per pixel of its length (``every``: one per
    path sample)."""
    fx, fy, cx, cy = focal_xy
    step = 1 if every else max(1, int(round(footprint / max(spacing, 1e-9))))
    q = path[::step]
    return np.stack([fy * q[:, 1] / q[:, 2] + cy, fx * q[:, 0] / q[:, 2] + cx], 1)


def _on_jumps(jumps: np.ndarray, px: np.ndarray) -> float:
    """Share of the image samples ``px (K, 2)`` (row, col) within a pixel of a depth jump
    (``jumps (H, W)``); NaN for none inside the image."""
    h, w = jumps.shape
    q = np.rint(px).astype(np.int64)
    inside = (q[:, 0] >= 0) & (q[:, 0] < h) & (q[:, 1] >= 0) & (q[:, 1] < w)
    if not inside.any():
        return float("nan")
    y, x = q[inside, 0], q[inside, 1]
    near = np.zeros(len(y), dtype=bool)
    for dy in (-1, 0, 1):       # the samples' own 3 x 3 neighbourhoods, not a dilation of the image
        for dx in (-1, 0, 1):
            yy, xx = y + dy, x + dx
            ok = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
            near[ok] |= jumps[yy[ok], xx[ok]]
    return float(near.mean())


def _side_planes(obj: np.ndarray, normals: np.ndarray, path: np.ndarray, footprint: float,
                 device: str | None):
    """Least-squares planes ``(centroid, unit normal towards the camera)`` of the object's points
    2-8 px either side of the line (as :func:`_two_surfaces` splits them), or None."""
    split = _split_sides(obj, normals, path, footprint, device, (2.0, 8.0))
    if split is None:
        return None
    p, _, side = split
    planes = []
    for sel in (side, ~side):
        if sel.sum() < 10:
            return None
        c, nv = _robust_plane(p[sel])
        nv = nv if nv @ c < 0 else -nv
        planes.append((c, nv))
    return planes


def _lower_first(planes, path: np.ndarray):
    """The two side planes ``((c, n), (c, n))`` of a step, the lower (farther) one first: the one
    farther along the camera's ray (from the origin) through the middle of ``path``. (The planes'
    own distances from the camera, ``|n . c|``, order them only where they are parallel: 8 deg
    apart at 0.35 m, a plate's tilt moves that distance by more than its thickness.)"""
    m = np.median(path, axis=0)

    def along_ray(plane) -> float:  # t of the plane's point t m on the ray (the same scale for both)
        c, n = plane
        den = float(n @ m)
        return float(n @ c) / den if abs(den) > 1e-6 else float(abs(n @ c))

    a, b = planes
    return (a, b) if along_ray(a) > along_ray(b) else (b, a)


def _lap_foot(path: np.ndarray, obj: np.ndarray, planes, footprint: float, sigma: float,
              device: str | None) -> np.ndarray | None:
    """A lap's seam from the upper plate's edge, dropped onto the lower plate.

    The upper plate's top surface ends at its edge, seen from either side (the foot is hidden
    from the upper side, and a pixel there mixes three surfaces from the lower side). The upper
    plane's inliers within 8 px of the path, moved along the lower plane's normal onto it, reach
    across the seam up to the edge: per path sample, the farthest of those within 3 mm along the
    path (its 95th percentile, across the path towards the lower plate) is where the edge stands
    over the foot. The path's ends without inliers of both planes beside them are left out. None
    when the planes are not those of a step or too few inliers are seen."""
    (cl, nl), (cu, nu) = _lower_first(planes, path)
    d, k = nearest_neighbor(obj, path, 8.0 * footprint, device=device)
    near = np.isfinite(d)
    tol = max(0.002, 3.0 * sigma)
    off_upper, off_lower = np.abs((obj - cu) @ nu), np.abs((obj - cl) @ nl)
    on_upper = near & (off_upper <= tol) & (off_lower > tol)
    if on_upper.sum() < 20:
        return None
    q = obj[on_upper] - ((obj[on_upper] - cl) @ nl)[:, None] * nl
    kk = k[on_upper]
    t = np.gradient(path, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    across = np.cross(nl, t)
    base = path - ((path - cl) @ nl)[:, None] * nl
    # Across-direction pointing from the upper plate towards the lower one.
    sgn = np.sign(np.median(((q - base[kk]) * across[kk]).sum(1)))
    across = -sgn * across if sgn != 0 else across
    spacing = float(np.median(np.linalg.norm(np.diff(path, axis=0), axis=1))) or 0.001
    w = max(1, int(round(0.003 / spacing)))
    u = ((q - base[kk]) * across[kk]).sum(1)
    order = np.argsort(kk)
    kk_s, u_s = kk[order], u[order]
    starts, ends = _windows(kk_s, len(path), w)
    shift = np.full(len(path), np.nan)
    for i in range(len(path)):
        if ends[i] - starts[i] >= 3:
            shift[i] = np.percentile(u_s[starts[i]:ends[i]], 95)
    ok = np.isfinite(shift)
    if ok.mean() < 0.6:
        return None
    # Both plates beside the path's ends, or they go: past the upper plate's end the marks follow
    # the lower plate's own edge, past the lower plate's end the upper plate's edge over the
    # table, neither of them a seam. Gaps inside are bridged.
    lower_starts, lower_ends = _windows(np.sort(k[near & (off_lower <= tol) & (off_upper > tol)]), len(path), w)
    lower_seen = lower_ends - lower_starts >= 3
    both = ok & lower_seen
    if not both.any():
        return None
    kept = np.flatnonzero(both)
    lo, hi = int(kept[0]), int(kept[-1]) + 1
    shift[~ok] = np.interp(np.flatnonzero(~ok), kept, shift[kept])
    return (base + shift[:, None] * across)[lo:hi]


def _windows(sorted_k: np.ndarray, n: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``n`` path samples, the slice ``[start, end)`` of ``sorted_k`` (the nearest path
    sample of each point, sorted) that falls within ``w`` samples of it."""
    samples = np.arange(n)
    return np.searchsorted(sorted_k, samples - w), np.searchsorted(sorted_k, samples + w + 1)


def _snap(path: np.ndarray, planes, kind: str, footprint: float) -> np.ndarray:
    """The path moved onto where the joint's geometry puts it, when that is within 2 px:

    - ``crease``: onto the line where the two side planes meet (the corner of a T or fillet:
      the marks of a crease spread over the pixels around it, the planes do not);
    - ``step``: along its camera ray onto the lower (farther) plane (the foot of a lap's step:
      the marks lie at the foot in the image, but a pixel there mixes the step's face, the
      upper plate's edge and the lower plate, so its depth is not the foot's)."""
    (ca, na), (cb, nb) = planes
    if kind == "crease":
        u = np.cross(na, nb)
        if np.linalg.norm(u) < 0.5:  # planes within 30 degrees: no well-defined corner line
            return path
        u /= np.linalg.norm(u)
        # The point of both planes nearest the path's centroid.
        m = path.mean(0)
        a = np.stack([na, nb, u])
        x0 = np.linalg.solve(a, np.array([na @ ca, nb @ cb, u @ m]))
        q = x0 + ((path - x0) @ u)[:, None] * u
    else:
        c, n = _lower_first(planes, path)[0]
        den = path @ n
        if np.any(np.abs(den) < 1e-9):
            return path
        q = path * ((c @ n) / den)[:, None]
    moved = np.linalg.norm(q - path, axis=1)
    return q if np.median(moved) <= 2.0 * footprint else path


def corner_offset(path: np.ndarray, planes) -> float:
    """Median distance (m) of the path from the line where the two side planes meet (inf when
    the planes are within 30 degrees of parallel: no corner line)."""
    (ca, na), (cb, nb) = planes
    u = np.cross(na, nb)
    if np.linalg.norm(u) < 0.5:
        return float("inf")
    u /= np.linalg.norm(u)
    m = path.mean(0)
    x0 = np.linalg.solve(np.stack([na, nb, u]), np.array([na @ ca, nb @ cb, u @ m]))
    r = path - x0
    r -= (r @ u)[:, None] * u
    return float(np.median(np.linalg.norm(r, axis=1)))


@dataclass
class ContactLine:
    path: np.ndarray        # (K, 3) principal curve through the marks
    marks: np.ndarray       # (m, 3) the marks' points
    kind: str               # "touching" (mostly creases) or "tight" (steps)
    pixels: np.ndarray      # flat indices of the object holding it
    terms: dict | None = None  # evidence: marked, marks_per_pixel, balance, crease_fraction, residual_px
    open_side: int = 0      # a foot line's: +1 the plane lies along t x p of the line (t its tangent,
    #                         p the ray to it), -1 against it, 0 not a foot line (both faces seen)


def _by_plane_side(foot: FootMarks, lines: list) -> list:
    """Each line of foot marks split by the side of the standing surface its plane pixels lie on,
    larger part first.

    A web standing on a plate, seen from above, may show the plate ending on both sides of it;
    the standing points nearest to each side are that side's edge of the web, a web's
    thickness (2-4 px) apart, and ``_lines`` links them into one line. A curve through both
    runs between the two feet or jumps from one to the other. The step from a mark's foot (its
    partner) back to its plane pixel points away from the standing surface, across the line:
    marks whose steps point opposite ways are two feet."""
    out = []
    for sel in lines:
        if len(sel) < 2 * MIN_LINE_MARKS:
            out.append(sel)
            continue
        feet = foot.partner[sel]
        # Across the line, in the plane: the line runs along its feet's main axis.
        _, _, vt = np.linalg.svd(feet - feet.mean(axis=0), full_matrices=False)
        normal = np.cross(vt[0], foot.plane[1])
        across = (foot.base[sel] - feet) @ normal
        parts = [sel[across > 0], sel[across <= 0]]
        if min(len(q) for q in parts) == 0 or not _side_by_side(foot, parts, vt[0], normal):
            out.append(sel)  # one side only, or a loop's two halves: one line
        else:
            out += sorted(parts, key=len, reverse=True)
    return out


def _side_by_side(foot: FootMarks, parts: list, along: np.ndarray, across: np.ndarray) -> bool:
    """Whether two sets of feet are a web's two sides: lines running side by side, closer
    across (``across``) than a quarter of the length they span along the line (``along``). The
    foot of a tube or a block standing on the plate, one line round it, has its plane on
    opposite sides of its two halves too, but they lie as far apart as the loop is long."""
    at = [foot.partner[q] for q in parts]
    gap = abs(float(np.median(at[0] @ across)) - float(np.median(at[1] @ across)))
    span = float(np.ptp(np.concatenate(at) @ along))
    return gap < 0.25 * span


def _foot_line(foot: FootMarks, obj: np.ndarray, noise_k: float, params, device: str | None,
               why: list) -> ContactLine | None:
    """The seam along the foot of a surface standing on the workpiece's plane (``foot_marks``):
    a principal curve through the standing surface's nearest points dropped onto the plane (the
    foot itself, however many of the plane's pixels before it were lost), of the first of the
    three longest lines (each split by its plane's side, :func:`_by_plane_side`) whose plane
    pixels reach the foot; ``open_side`` says which side of it the plane lies on."""
    fp = foot.footprint
    for sel in _by_plane_side(foot, foot.lines[:3]):
        if len(sel) < 10:
            why.append("foot line: fewer than 10 marks")
            continue
        marks = foot.partner[sel]
        # The plane's last pixels reach the foot: their distance across to the dropped points
        # (about one per pixel along the line). An occluded side ends short of it.
        db, _ = nearest_neighbor(foot.base[sel], marks, 30.0 * fp, device=device)
        offset_px = float(np.median(np.where(np.isfinite(db), db, 30.0 * fp))) / fp
        if offset_px > params.groove.max_foot_offset:
            why.append("foot line: the plane ends short of the foot")
            continue
        curve = _curve_through(marks, 3.0 * fp, params, device)
        if curve is None:
            why.append("foot line: no curve through the marks")
            continue
        path, length, marked = curve
        extent = float(np.linalg.norm(path[-1] - path[0]))
        if length < params.interface.min_seam_length or extent < params.interface.min_seam_length:
            why.append("foot line: too short")
            continue
        dm, _ = nearest_neighbor(marks, path, 6.0 * fp, device=device)
        near = np.isfinite(dm)
        spread_px = float(MAD_TO_SIGMA * np.median(dm[near])) / fp if near.any() else np.inf
        z = float(np.median(path[:, 2]))
        height = float(np.median(foot.height[sel]))
        terms = {"foot_offset_px": offset_px, "foot_height_m": height,
                 "marked": marked, "marks_per_pixel": len(sel) * fp / extent, "spread_px": spread_px,
                 "residual_px": spread_px, "length_px": length / fp,
                 "expected_error": float(np.hypot(noise_k * z * z, fp / np.sqrt(3.0)))
                 / params.confidence.path_tolerance}
        kind = "fillet" if height > params.groove.max_step else "lap"
        # The plane's side of the line: its pixels lie across the line from their feet.
        _, k = nearest_neighbor(marks, path, 6.0 * fp, device=device)
        on = k >= 0
        across = across_line(path)[k[on]]
        side = float(np.median(((foot.base[sel][on] - marks[on]) * across).sum(1))) if on.any() else 0.0
        return ContactLine(path=path, marks=marks, kind=kind, pixels=obj, terms=terms,
                           open_side=int(np.sign(side)))
    return None


def find_contact(points: np.ndarray, obj: np.ndarray | None, jumps: np.ndarray, concave: np.ndarray,
                 normals: np.ndarray, noise_k: float, focal: float, params, device: str | None,
                 groove: GrooveMarks | None = None, camera: tuple[float, float, float, float] | None = None,
                 why: list | None = None, valid: np.ndarray | None = None,
                 outline: np.ndarray | None = None) -> ContactLine | None:
    """The contact line on the workpiece object ``obj`` (its flat pixel indices, from
    :func:`workpiece_object`; None: there is none); ``groove`` adds its marks and the groove
    evidence (``camera``: fx, fy, cx, cy of the crop's pixels). ``outline`` (H, W): the mask the
    groove marks were found on (the object with the pixels inside its outline,
    :func:`_groove.with_gap_pixels`), which marks must lie 2 px inside (``groove.inner``, where the
    groove's flush slits may count as inside); default the object."""
    shape = jumps.shape
    flat = points.reshape(-1, 3)
    best = None
    why = [] if why is None else why  # the reasons a candidate line was rejected, for the caller
    if obj is None:
        return None
    obj_points, obj_normals = flat[obj].astype(np.float64), normals.reshape(-1, 3)[obj]
    mask = np.zeros(jumps.size, dtype=bool)
    mask[obj] = True
    mask = mask.reshape(shape)
    inner = groove.inner if groove is not None else erode(mask if outline is None else outline, 2)
    crease = concave & inner
    # Candidate mark sets: the three strongest lines of groove marks (linked and checked for
    # lining up in ``_groove``), or without them the creases and depth jumps inside the object.
    if groove is not None and groove.lines:
        candidates = [(np.sort(f[inner.reshape(-1)[f]]), True) for f in groove.lines[:3]]
    else:
        candidates = [(np.flatnonzero(((groove.marks if groove is not None else crease)
                                       | (jumps & inner)).reshape(-1)), False)]
    for idx, linked in candidates:
        if len(idx) < MIN_LINE_MARKS:
            why.append(f"contact line: fewer than {MIN_LINE_MARKS} marks on the object")
            continue
        marks = flat[idx].astype(np.float64)
        z = float(np.median(marks[:, 2]))
        if not linked:
            # Marks on a line have neighbours along it; scattered noise does not.
            dense = radius_count(marks, marks, 3.0 * z / focal, device=device) >= 4
            marks, idx = marks[dense], idx[dense]
            if len(idx) < 10:
                why.append("contact line: marks do not line up")
                continue
        curve = _curve_through(marks, 3.0 * z / focal, params, device)
        if curve is None:
            why.append("contact line: no curve through the marks")
            continue
        path, length, marked = curve
        if length < params.interface.min_seam_length or marked < MIN_MARKED:
            why.append("contact line: too short or too sparsely marked")
            continue
        # A line of marks has about one per pixel of its length; a few clumps do not.
        extent = float(np.linalg.norm(path[-1] - path[0]))
        if extent < params.interface.min_seam_length or (
                not linked and len(marks) < MIN_MARKS_PER_PIXEL * extent / (z / focal)):
            why.append("contact line: fewer marks than pixels along it")
            continue
        # A joint divides its object in two; a line along an object's own edge does not.
        balance = _balance(obj_points, path, obj_normals, device)
        if balance < MIN_BALANCE:
            why.append("contact line: does not divide the object")
            continue
        score = length * marked
        if best is None or (not linked and score > best[0]):
            crease_fraction = float(crease.reshape(-1)[idx].mean())
            kind = "touching" if crease_fraction > 0.5 else "tight"
            dm, _ = nearest_neighbor(marks, path, 6.0 * z / focal, device=device)
            near = np.isfinite(dm)
            residual_px = float(np.sqrt(np.mean(dm[near] ** 2)) / (z / focal)) if near.any() else np.inf
            # The same spread, robustly (px): 1.4826 x the marks' median distance, a Gaussian band's
            # sigma as the RMS is, but not pulled past the band's width by the few marks of noise
            # within 6 px. A crease's marks spread over a band around it (depth noise, multipath in
            # the corner); its place is tested by the side planes meeting there (``corner_px``).
            spread_px = (float(MAD_TO_SIGMA * np.median(dm[near])) / (z / focal)) if near.any() else np.inf
            near_sides = _two_surfaces(obj_points, obj_normals, path, z / focal, device)
            angle, step = near_sides.angle, near_sides.step
            # Flush sides must stay flush farther out: a line beside a lap's step has its near
            # bands on the lower plate, its far band on the upper one.
            far_sides = _two_surfaces(obj_points, obj_normals, path, z / focal, device, band=(8.0, 16.0))
            step_far = far_sides.step
            terms = {"side_angle": angle, "side_angle_far": far_sides.angle,
                     "plane_angle_far": far_sides.plane_angle, "step_px": step / (z / focal), "step_m": step,
                     "step_far_m": step_far, "lap_step_m": near_sides.lap_step,
                     "lap_step_far_m": far_sides.lap_step, "marked": marked,
                     "marks_per_pixel": len(marks) * (z / focal) / extent, "balance": balance,
                     "crease_fraction": crease_fraction, "near_fraction": float(near.mean()),
                     "residual_px": residual_px, "spread_px": spread_px, "length_px": length / (z / focal),
                     # A line is placed to its pixel (RMS f / sqrt(3)) and the depth noise at its
                     # range, at best: over the weld's tolerance (see _confidence, expected_error).
                     "expected_error": float(np.hypot(noise_k * z * z, (z / focal) / np.sqrt(3.0)))
                     / params.confidence.path_tolerance}
            if groove is not None and camera is not None:
                planes = _side_planes(obj_points, obj_normals, path, z / focal,
                                      device)
                fp = z / focal
                window = max(3, int(round(3.0 * fp / params.path.spacing)))  # 3 px of path
                path = trim_ends(groove, path, _path_pixels(path, camera, fp, params.path.spacing, every=True),
                                 window)
                # A lap's plates are parallel where no normal's window spans the step: 8-16 px out.
                lap = (float(np.fmax(far_sides.angle, far_sides.plane_angle)) < FLAT_SIDES_DEG
                       and float(np.fmin(near_sides.lap_step, far_sides.lap_step)) >= params.groove.min_step)
                if planes is not None and angle >= CREASE_DEG:
                    # Where the fitted planes are nearly parallel (a crease the sensor rounded), they
                    # meet at the line only if no step separates them. Measured wherever the sides
                    # bend, so that the crease's key is tested even where the line is a lap's.
                    off = corner_offset(path, planes)
                    terms["corner_px"] = (off if np.isfinite(off) else step) / (z / focal)
                if planes is not None and lap:
                    foot = _lap_foot(path, obj_points, planes, z / focal,
                                     groove.sigma, device)
                    path = foot if foot is not None else _snap(path, planes, "step", z / focal)
                elif planes is not None and angle >= CREASE_DEG:
                    path = _snap(path, planes, "crease", z / focal)
                if not lap and angle < FLAT_SIDES_DEG and step < params.groove.min_step:
                    # Flush sides: a tight gap, whose marks see into it; the seam is on the surface.
                    on_surface = _on_surface(flat, idx, groove)
                    refit = _without_hooks(fit_path(on_surface, params, device)[0], 3.0 * z / focal)
                    if len(refit) >= 2:
                        path = refit
                        marks = on_surface
                terms["groove_sigma"] = groove_strength(
                    groove, _path_pixels(path, camera, z / focal, params.path.spacing))
                terms["jump_fraction"] = _on_jumps(jumps, _path_pixels(path, camera, z / focal, params.path.spacing,
                                                                       every=True))
            best = (score, ContactLine(path=path, marks=marks, kind=kind, pixels=obj, terms=terms))
            if linked:
                break  # the candidates come strongest first: the first that passes is the seam
    found = None if best is None else best[1]
    sure = 0.0 if found is None else contact_confidence(found.terms or {}, params)[0]
    if sure < params.confidence.min_confidence and valid is not None and groove is not None:
        # No line of marks passed, or none is sure: the joint's face may be seen at grazing
        # incidence, leaving a strip of nothing between the plane and the surface standing on it
        # (``foot_marks``); the surer of the two lines is the seam.
        foot = foot_marks(points, mask, valid, focal, params)
        line = _foot_line(foot, obj, noise_k, params, device, why) if foot is not None else None
        if line is not None and (found is None or contact_confidence(line.terms, params)[0] > sure):
            return line
    return found


def _curve_through(marks: np.ndarray, reach: float, params, device: str | None
                   ) -> tuple[np.ndarray, float, float] | None:
    """The weld path fitted through a line's ``marks`` (N, 3), without hooks (:func:`_without_hooks`):
    ``(path (K, 3), length m, the share of its samples with a mark within reach m)``; None when no
    curve fits."""
    path = _without_hooks(fit_path(marks, params, device)[0], reach)
    if len(path) < 2:
        return None
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    d, _ = nearest_neighbor(path, marks, reach, device=device)
    return path, length, float(np.isfinite(d).mean())


def _without_hooks(path: np.ndarray, reach: float) -> np.ndarray:
    """The longest piece of ``path (K, 3)`` that nowhere turns by ``MAX_TURN_DEG`` or more between
    its chords ``reach`` m before and after a sample: a line of marks that runs into another edge
    (a plate's outline beside a tight gap's end) bends the curve through both back on itself."""
    if len(path) < 5:
        return path
    step = float(np.median(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    k = max(1, int(round(reach / max(step, 1e-9))))
    if len(path) <= 2 * k:
        return path
    i = np.arange(k, len(path) - k)
    a, b = path[i] - path[i - k], path[i + k] - path[i]
    cos = (a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    cut = i[cos <= np.cos(np.radians(MAX_TURN_DEG))]
    if len(cut) == 0:
        return path
    bounds = np.r_[0, cut, len(path) - 1]
    lengths = [float(np.linalg.norm(np.diff(path[lo:hi + 1], axis=0), axis=1).sum())
               for lo, hi in zip(bounds[:-1], bounds[1:])]
    j = int(np.argmax(lengths))
    return path[bounds[j]:bounds[j + 1] + 1]
