"""Beyond the paper: the marks a joint leaves on one object's surface where no gap is seen.

A tight gap (1-4 mm: 0.4-2 pixels), a T or corner fillet and a lap joint all
leave the same kind of trace in an organized cloud: a line of pixels lying
*behind* the surface their neighbours form. In a tight gap some pixels see into
the gap (or, on a sensor that averages over its pixel, read a mixed, deeper
depth); a concave crease lies behind the chord of its two faces; the foot of a
lap's step lies behind the plane that its window fits across the step.

The stage measures exactly that, in the units of the frame's own noise:

1. per pixel of the workpiece, the residual ``e = n . (c - p)`` of its local plane
   fit (``kernels.local_fit``; window ``groove.fit_radius`` on the surface, jump-aware);
2. ``z = (e - median e) / s`` with ``s`` the residual's robust spread over the
   workpiece (1.4826 MAD): no noise model of a particular sensor is assumed;
3. the best oriented line mean of ``z`` through each pixel (``kernels.line_filter``;
   segments ``2 groove.line_half_length`` long), times ``sqrt`` of its tap count:
   a line's significance in sigmas, ``T``;
4. marks: pixels whose ``T`` is at least ``groove.mark_sigma`` and a maximum across
   their line's direction (non-maximum suppression), inside the object's outline.

``_contact`` fits the seam through these marks (with the creases and depth jumps
it already has), and ``groove_strength`` measures along a fitted line how far
its pixels lie behind the surface, the evidence that a seam without a crease is
a joint and not a line drawn over a smooth surface.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from weldseam.cloud.pixels import dilate, erode, shift
from weldseam.kernels.line_filter import LineFilterParams, line_means
from weldseam.kernels.local_fit import LocalFitParams, local_plane_residual

MAD_TO_SIGMA = 1.4826
LINK_ANGLE_DEG = 20.0  # linked marks' directions agree this well (a seam curves less over 2 segments)


@dataclass
class GrooveMarks:
    marks: np.ndarray        # (H, W) bool, the crop's pixels marked
    lines: list              # flat crop indices of the marks linked into lines, strongest first
    z: np.ndarray            # (H, W) float32, residual in robust sigmas (NaN off the workpiece)
    residual: np.ndarray     # (H, W) float32, m
    normal: np.ndarray       # (H, W, 3) float32, the local planes' normals
    sigma: float             # m, the residual's robust spread
    footprint: float         # m per pixel at the workpiece
    inner: np.ndarray        # (H, W) bool, where marks may lie: 2 px inside the outline
    mask: np.ndarray         # (H, W) bool, the object's pixels the marks were found on
    box: tuple               # (rows, cols) slices: the object's rectangle the marks were found in
    # On ``box`` only (what :func:`with_flush_slits` draws the marks again from):
    significance: np.ndarray  # float32, the best line mean through each pixel in sigmas (-inf none)
    direction: np.ndarray    # float64, that line's direction (rad, image x towards y)
    peak: np.ndarray         # bool, a maximum of ``significance`` across that direction
    half: int                # px, the lines' half-length


def _robust_plane(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane (centroid, unit normal) of ``q (n, 3)``, refitted twice on the points
    within 2.5 robust sigmas of it: a side's band may hold a few points of the other plate (seen
    past an occluding edge), which would tilt a plain fit towards it and hide the step."""
    keep = np.ones(len(q), dtype=bool)
    c, n = q.mean(0), np.array([0.0, 0.0, 1.0])
    for _ in range(3):
        sub = q[keep]
        if len(sub) < 3:
            break
        c = sub.mean(0)
        _, vecs = np.linalg.eigh((sub - c).T @ (sub - c))
        n = vecs[:, 0]
        r = np.abs((q - c) @ n)
        keep = r <= max(2.5 * 1.4826 * float(np.median(r)), 1e-4)
    return c, n


def _box(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    return (slice(max(0, ys.min() - pad), min(h, ys.max() + 1 + pad)),
            slice(max(0, xs.min() - pad), min(w, xs.max() + 1 + pad)))


def _lines(marks: np.ndarray, ang: np.ndarray, strength: np.ndarray, half: int, min_support: int = 2
           ) -> list[np.ndarray]:
    """The marks linked into lines, strongest first: flat indices (into ``marks``) per line.

    Two marks link when each lies on the other's line (within ``2 half`` px along its direction
    and 1.5 px across) and their directions agree within ``LINK_ANGLE_DEG``; a mark with fewer
    than ``min_support`` links is noise. A line's strength is the sum of its marks' ``strength``
    (significance in sigmas): a seam is long and consistently behind its surface, noise peaks
    stand alone or in short, weak clumps. Links are looked up in the image along each mark's
    own direction (``O(marks x segment)``, not all pairs)."""
    h, w = marks.shape
    ys, xs = np.nonzero(marks)
    m = len(ys)
    if m == 0:
        return []
    index = np.full(marks.shape, -1, dtype=np.int64)
    index[ys, xs] = np.arange(m)
    a = ang[ys, xs]
    t = np.stack([np.cos(a), np.sin(a)], 1)
    nrm = np.stack([-t[:, 1], t[:, 0]], 1)
    steps = np.concatenate([np.arange(-2 * half, 0), np.arange(1, 2 * half + 1)]).astype(np.float64)
    src, dst = [], []
    for across in (-1.0, 0.0, 1.0):
        qx = np.rint(xs[:, None] + steps[None, :] * t[:, None, 0] + across * nrm[:, None, 0]).astype(np.int64)
        qy = np.rint(ys[:, None] + steps[None, :] * t[:, None, 1] + across * nrm[:, None, 1]).astype(np.int64)
        inside = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
        j = np.where(inside, index[np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)], -1)
        i_idx, k_idx = np.nonzero(j >= 0)
        src.append(i_idx)
        dst.append(j[i_idx, k_idx])
    i, j = np.concatenate(src), np.concatenate(dst)
    keep = i != j
    i, j = i[keep], j[keep]
    # Directions agree, and i lies on j's line as well.
    same = np.abs((t[i] * t[j]).sum(1)) >= np.cos(np.radians(LINK_ANGLE_DEG))
    d = np.stack([xs[i] - xs[j], ys[i] - ys[j]], 1).astype(np.float64)
    across_j = np.abs((d * nrm[j]).sum(1))
    along_j = np.abs((d * t[j]).sum(1))
    ok = same & (across_j <= 1.5) & (along_j <= 2 * half)
    i, j = i[ok], j[ok]
    if len(i):
        pair = np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)], 1), axis=0)
        i, j = pair[:, 0], pair[:, 1]
    links = np.bincount(i, minlength=m) + np.bincount(j, minlength=m)
    alive = links >= min_support
    both = alive[i] & alive[j]
    i, j = i[both], j[both]
    # Connected components of the link graph: smallest label spreads over links (with jumps).
    label = np.arange(m)
    while True:
        lo = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, lo)
        np.minimum.at(new, j, lo)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    flat = ys * w + xs
    wgt = strength[ys, xs]
    out = []
    for r in np.unique(label[alive]):
        sel = alive & (label == r)
        if sel.sum() >= 3:
            out.append((float(wgt[sel].sum()), flat[sel]))
    out.sort(key=lambda x: -x[0])
    return [f for _, f in out]


def with_gap_pixels(obj_mask: np.ndarray, points: np.ndarray, reach: int = 2) -> np.ndarray:
    """``obj_mask (H, W)`` with every measured pixel that the object mask left out inside a slit
    of it, deeper than the object on both sides: the nearest object pixel within ``reach`` px
    along a row, a column or a diagonal, either way, lies nearer the camera than it does.

    A gap narrower than a pixel or two is seen only by such pixels: each sees into the gap (the
    far cut face, or the table under thin plates, whose height leaves it out of the objects) or
    mixes the rims with what lies below it (which the flying-pixel filter removes), and reads
    deeper than the surface either side: that is the groove. Across an occluding edge (a T joint's
    web seen over its flange) a mixed pixel lies between the near and the far surface, not behind
    both; along a jagged edge it can have the web on both sides and pass, which is why the
    pipeline looks here only where the object alone shows no line. What lies beside the object's
    silhouette has the object on one side only."""
    z = points[..., 2]
    measured = np.isfinite(z)
    slit = np.zeros_like(obj_mask)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        sides = []
        for sign in (1, -1):
            nearest = np.full(z.shape, np.nan, dtype=z.dtype)
            for k in range(reach, 0, -1):   # the nearer pixel overrides the farther
                on = shift(obj_mask, sign * k * dy, sign * k * dx, False)
                nearest = np.where(on, shift(z, sign * k * dy, sign * k * dx, np.nan), nearest)
            sides.append(nearest)
        with np.errstate(invalid="ignore"):
            slit |= (z > sides[0]) & (z > sides[1])
    return obj_mask | (slit & measured)


def flush_slits(mask: np.ndarray, points: np.ndarray, normal: np.ndarray, max_step: float,
                reach: int = 2) -> np.ndarray:
    """The pixels without a measurement inside a slit of ``mask (H, W)`` with flush sides: along a
    row, a column or a diagonal the nearest mask pixel within ``reach`` px either way exists, and
    the two sides' points lie within ``max_step`` (m) of each other's local plane (``normal (H, W,
    3)``; the mean of the two distances). A gap narrower than two pixels loses most of its own
    pixels (mixed returns, dropped as flying): across it, its sides are flush. Across a lap's step
    or an occluding edge they lie a step apart; but along the step a hole has the same plate on
    both sides and passes too, which is why the pipeline looks at slits only where no contact
    line is found without them."""
    h, w = mask.shape
    slit = np.zeros(mask.shape, dtype=bool)
    ys, xs = np.nonzero(~np.isfinite(points[..., 2]) & ~mask & dilate(mask, reach))
    if len(ys) == 0:
        return slit
    flat_p, flat_n, flat_m = points.reshape(-1, 3), normal.reshape(-1, 3), mask.reshape(-1)
    found = np.zeros(len(ys), dtype=bool)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        sides = []
        for sign in (1, -1):
            at = np.full(len(ys), -1, dtype=np.int64)   # the nearest mask pixel that way, -1 none
            for k in range(reach, 0, -1):                 # the nearer overrides the farther
                y, x = ys + sign * k * dy, xs + sign * k * dx
                inside = (y >= 0) & (y < h) & (x >= 0) & (x < w)
                f = np.where(inside, y * w + x, 0)
                at = np.where(inside & flat_m[f], f, at)
            sides.append(at)
        a, b = sides
        both = (a >= 0) & (b >= 0)
        d = flat_p[b[both]] - flat_p[a[both]]
        with np.errstate(invalid="ignore"):
            step = 0.5 * (np.abs((flat_n[a[both]] * d).sum(1)) + np.abs((flat_n[b[both]] * d).sum(1)))
        found[np.flatnonzero(both)[step <= max_step]] = True
    slit[ys[found], xs[found]] = True
    return slit


def groove_marks(points: np.ndarray, obj_mask: np.ndarray, focal: float, params, device: str | None
                 ) -> GrooveMarks | None:
    """Marks of ``obj_mask (H, W)`` (one object of the organized crop ``points``), or None
    when the object is too small to fit planes on."""
    g = params.groove
    if obj_mask.sum() < 50:
        return None
    z_obj = float(np.median(points[..., 2][obj_mask]))
    footprint = z_obj / focal
    radius = int(np.clip(round(g.fit_radius / footprint), 2, 12))
    half = int(np.clip(round(g.line_half_length / footprint), 3, 24))
    # Everything below happens on the object's own rectangle (plus the window's reach).
    sy, sx = _box(obj_mask, radius + 1)
    pts, m = points[sy, sx], obj_mask[sy, sx]
    fit = local_plane_residual(pts, m, LocalFitParams(radius=radius, focal=focal, stride=max(1, radius // 3)),
                               device=device)
    e = fit.residual
    fin = np.isfinite(e)
    if fin.sum() < 50:
        return None
    med = float(np.median(e[fin]))
    sigma = MAD_TO_SIGMA * float(np.median(np.abs(e[fin] - med)))
    if not sigma > 0:
        return None
    z = ((e - med) / sigma).astype(np.float32)
    # Only lines through pixels half a sigma behind the median surface are worth the taps: the
    # maximum across a groove lies on a pixel that sees into it (about a third of the pixels).
    best, k = line_means(z, LineFilterParams(half_length=half, orientations=g.orientations, min_value=0.5),
                         device=device)
    t = best * np.float32(np.sqrt(2 * half + 1))
    tf = np.where(np.isfinite(t), t, -np.inf)
    # Non-maximum suppression across each pixel's best direction.
    h, w = m.shape
    ang = np.pi * np.maximum(k, 0) / g.orientations
    ys, xs = np.mgrid[0:h, 0:w]
    ox, oy = np.rint(-np.sin(ang)).astype(np.int64), np.rint(np.cos(ang)).astype(np.int64)
    ya, xa = np.clip(ys + oy, 0, h - 1), np.clip(xs + ox, 0, w - 1)
    yb, xb = np.clip(ys - oy, 0, h - 1), np.clip(xs - ox, 0, w - 1)
    peak = (tf >= tf[ya, xa]) & (tf >= tf[yb, xb])

    def full(a, fill):
        out = np.full(obj_mask.shape + a.shape[2:], fill, dtype=a.dtype)
        out[sy, sx] = a
        return out

    significance = tf.astype(np.float32)
    marks, lines, inner = _marks_and_lines(m, significance, ang, peak, half, g.mark_sigma, (sy, sx), obj_mask.shape)
    return GrooveMarks(marks=marks, lines=lines, z=full(z, np.float32(np.nan)), residual=full(e, np.float32(np.nan)),
                       normal=full(fit.normal, np.float32(np.nan)), sigma=sigma, footprint=footprint, inner=inner,
                       mask=obj_mask, box=(sy, sx), significance=significance, direction=ang, peak=peak, half=half)


def _marks_and_lines(mask: np.ndarray, significance: np.ndarray, direction: np.ndarray, peak: np.ndarray,
                     half: int, mark_sigma: float, box: tuple, shape: tuple) -> tuple[np.ndarray, list, np.ndarray]:
    """``(marks, lines, inner)`` of the crop (``shape``) from the object's rectangle ``box``
    (``mask`` and the line filter's outputs on it): marks are the pixels whose line significance
    is at least ``mark_sigma`` and a maximum across the line, 2 px inside the outline (mixed
    pixels line a silhouette, and a hole); lines as flat crop indices, strongest first. Linked on
    the rectangle, where the marks were found: the lines' pixel steps are rounded from there (a
    shifted origin rounds ties the other way)."""
    sy, sx = box
    inner_local = erode(mask, 2)
    marks_local = peak & (significance >= mark_sigma) & inner_local
    lines_local = _lines(marks_local, direction, np.where(np.isfinite(significance), significance, 0.0), half)
    w0 = shape[1]
    lines = []
    for f in lines_local:
        yy, xx = np.divmod(f, marks_local.shape[1])
        lines.append((yy + sy.start) * w0 + (xx + sx.start))
    marks = np.zeros(shape, dtype=bool)
    inner = np.zeros(shape, dtype=bool)
    marks[sy, sx], inner[sy, sx] = marks_local, inner_local
    return marks, lines, inner


def with_flush_slits(gm: GrooveMarks, points: np.ndarray, max_step: float, mark_sigma: float
                     ) -> tuple[GrooveMarks, int]:
    """``gm`` with its marks and lines drawn again where its mask's flush slits (:func:`flush_slits`,
    sides within ``max_step`` m; ``points`` the crop's) count as the object's, and the number of
    slit pixels. The slits lie within 2 px of the mask, so inside its rectangle."""
    sy, sx = gm.box
    mask = gm.mask[sy, sx]
    slits = flush_slits(mask, points[sy, sx], gm.normal[sy, sx], max_step)
    marks, lines, inner = _marks_and_lines(mask | slits, gm.significance, gm.direction, gm.peak, gm.half,
                                           mark_sigma, gm.box, gm.mask.shape)
    return replace(gm, marks=marks, lines=lines, inner=inner), int(slits.sum())


def _band(z: np.ndarray, px: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """Per image sample ``px (K, 2)`` (row, col) of a line: the best ``z`` within a pixel across the
    line at ``offset`` px to its side (-inf where none)."""
    k = len(px)
    h, w = z.shape
    t = np.gradient(px, axis=0) if k > 1 else np.zeros_like(px)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([t[:, 1], -t[:, 0]], 1)
    best = np.full(k, -np.inf)
    for d in (-1.0, 0.0, 1.0):
        q = np.rint(px + (offset + d) * nrm).astype(np.int64)
        inside = (q[:, 0] >= 0) & (q[:, 0] < h) & (q[:, 1] >= 0) & (q[:, 1] < w)
        v = np.full(k, np.nan, dtype=np.float64)
        v[inside] = z[q[inside, 0], q[inside, 1]]
        best = np.maximum(best, np.where(np.isfinite(v), v, -np.inf))
    return best


def trim_ends(gm: GrooveMarks, path: np.ndarray, path_px: np.ndarray, window: int, level: float = 1.0
              ) -> np.ndarray:
    """The path (K, 3) without the ends where its own pixels ``path_px (K, 2)`` stop lying behind
    the surface: from each end, samples go while the mean band ``z`` (:func:`_band`) over the next
    ``window`` samples is below ``level`` sigmas. The line means that made the marks reach half a
    segment past a line's end (a segment still mostly on it); the pixels themselves do not (noise
    alone: about 0.85)."""
    b = _band(gm.z, path_px)
    b = np.where(np.isfinite(b), b, 0.0)
    k = len(b)
    if k < 2 * window + 2:
        return path
    run = np.convolve(b, np.ones(window) / window, mode="valid")  # run[i]: mean of b[i:i+window]
    good = np.flatnonzero(run >= level)
    if len(good) == 0:
        return path
    lo, hi = int(good[0]), int(good[-1]) + window
    return path[lo:hi] if hi - lo >= 2 else path


def groove_strength(gm: GrooveMarks, path_px: np.ndarray, flank_px: float = 4.0) -> float:
    """Significance (sigmas) of a fitted line being a groove: along its image samples
    ``path_px (K, 2)`` (row, col, float), the mean over samples of the best ``z`` within a
    pixel across the line, minus the same at ``flank_px`` to either side, times ``sqrt(K)``.
    On a smooth surface the line and its flanks have the same statistics (0 on average);
    a groove, crease or step foot lies behind its flanks."""
    if len(path_px) < 4:
        return 0.0
    centre, left, right = _band(gm.z, path_px), _band(gm.z, path_px, -flank_px), _band(gm.z, path_px, flank_px)
    flank = np.maximum(left, right)  # the stricter comparison: the higher flank
    ok = np.isfinite(centre) & np.isfinite(flank)
    if ok.sum() < 4:
        return 0.0
    diff = centre[ok] - flank[ok]
    return float(np.mean(diff) * np.sqrt(ok.sum()) / max(float(np.std(diff)), 0.5))


@dataclass
class FootMarks:
    """The foot of a surface standing on the workpiece's plane (``foot_marks``)."""

    lines: list              # per line, indices into ``pixels`` / ``partner``, strongest (longest) first
    pixels: np.ndarray       # (m,) flat crop indices of the plane's last pixels before the standing surface
    partner: np.ndarray      # (m, 3) the standing surface's nearest point, dropped onto the plane
    height: np.ndarray       # (m,) m, how far above the plane that point stands
    base: np.ndarray         # (m, 3) the plane's last pixels' points
    plane: tuple             # (centroid, unit normal towards the camera) of the workpiece's plane
    sigma: float             # m, the plane's robust residual spread
    footprint: float         # m per pixel at the workpiece


def _box_mean(a: np.ndarray, r: int) -> np.ndarray:
    """Mean of ``a (H, W)`` over a (2r+1)^2 window (edge-padded), by integral image."""
    p = np.pad(a, r + 1, mode="edge").cumsum(0).cumsum(1)
    k = 2 * r + 1
    s = p[k:, k:] - p[:-k, k:] - p[k:, :-k] + p[:-k, :-k]
    return s[:a.shape[0], :a.shape[1]] / (k * k)


def foot_marks(points: np.ndarray, obj_mask: np.ndarray, valid: np.ndarray, focal: float, params
               ) -> FootMarks | None:
    """Where a surface stands on the workpiece's plane: the plane's last pixels before it.

    A T joint's web or a lap's upper plate seen at a slant shows its face at grazing incidence:
    the face's pixels drop out or lie so far apart that they form an object of their own, and the
    crease between it and the plane leaves no marks (no pixel there has neighbours on both
    surfaces). What is seen is the plane ending, and past a strip of at most ``groove.foot_reach``
    px of nothing, a surface standing at least ``groove.min_step`` above the plane. Dropped along
    the plane's normal, that surface's nearest point lands on its foot: the joint. Each of the
    plane's last pixels with a standing surface within reach across its edge gets the nearest
    (in 3-D, dropped) of those; they are linked into lines as the groove marks are (``_lines``).
    Whether the plane reaches the foot (``groove.max_foot_offset``) is judged per line by the
    contact stage: a surface seen *in front of* the plane, occluding it, lands its own height times
    the cotangent of the view's elevation short of the plane's last pixels, across the line (along
    it, the image's slant moves a standing point's foot by as much). None when the workpiece is not
    mostly one plane."""
    g = params.groove
    if obj_mask.sum() < 200:
        return None
    # Everything below happens on the object's own rectangle (plus the search's reach).
    h0, w0 = obj_mask.shape
    sy, sx = _box(obj_mask, int(g.foot_reach) + 4)
    points, obj_mask, valid = points[sy, sx], obj_mask[sy, sx], valid[sy, sx]
    flat_mask = obj_mask.reshape(-1)
    flat = points.reshape(-1, 3)
    sample = flat[np.flatnonzero(flat_mask)[::8]].astype(np.float64)  # a plane to a fraction of a mm
    c, n = _robust_plane(sample)
    n = n if n @ c < 0 else -n  # towards the camera (at the origin)
    r = np.abs((sample - c) @ n)
    sigma = MAD_TO_SIGMA * float(np.median(r))
    tol = max(3.0 * sigma, 0.25 * g.min_step)
    if float((r <= tol).mean()) < 0.5:
        return None
    h, w = obj_mask.shape
    z_obj = float(np.median(sample[:, 2]))
    footprint = z_obj / focal
    fin = valid & np.isfinite(points[..., 2])
    height = np.full((h, w), np.nan)
    height[fin] = (points[fin].astype(np.float64) - c) @ n
    on_plane = obj_mask & (np.abs(np.nan_to_num(height, nan=np.inf)) <= tol)
    # Standing: clear of the plane's own noise (twice its inlier band) and a plate's step at least.
    standing = fin & (np.nan_to_num(height, nan=-np.inf) >= max(g.min_step, 2.0 * tol))
    if not standing.any():
        return None
    # The boundary's direction from the standing mask's blurred gradient (a few degrees, not the
    # 45 of the search directions).
    blur = _box_mean(standing.astype(np.float64), 3)
    gy, gx = np.gradient(blur)
    reach = int(g.foot_reach)
    best_off = np.full((h, w), np.inf)
    best_q = np.full((h, w), -1, dtype=np.int64)
    ys, xs = np.nonzero(on_plane & ~erode(on_plane, 1) & dilate(standing, reach))
    # A pixel stops the search when it is the plane again or lies behind it (the table, the floor
    # seen past the plane's edge); pixels between the plane and a standing surface's threshold (a
    # face's lowest pixels, a mixed return) are passed over.
    stop = on_plane | (fin & (np.nan_to_num(height, nan=np.inf) < -tol))
    gn = np.hypot(gx[ys, xs], gy[ys, xs])
    ux, uy = gx[ys, xs] / np.maximum(gn, 1e-12), gy[ys, xs] / np.maximum(gn, 1e-12)
    for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
        # Only across the boundary, towards the standing surface (within 45 degrees of the way
        # it lies): along the boundary a search finds the surface farther along the foot.
        toward = (dx * ux + dy * uy) / np.hypot(dx, dy) >= np.cos(np.pi / 4) - 1e-9
        open_ = toward.copy()
        for k in range(1, reach + 1):
            qy, qx = ys + k * dy, xs + k * dx
            inside = (qy >= 0) & (qy < h) & (qx >= 0) & (qx < w)
            qyc, qxc = np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)
            seen = inside & (stop[qyc, qxc] | standing[qyc, qxc])
            hit = open_ & inside & standing[qyc, qxc]
            if hit.any():
                q = flat[qyc[hit] * w + qxc[hit]].astype(np.float64)
                drop = q - ((q - c) @ n)[:, None] * n
                off = np.linalg.norm(drop - flat[ys[hit] * w + xs[hit]], axis=1)
                better = off < best_off[ys[hit], xs[hit]]
                yy, xx = ys[hit][better], xs[hit][better]
                best_off[yy, xx] = off[better]
                best_q[yy, xx] = (qyc[hit] * w + qxc[hit])[better]
            open_ &= ~seen  # the first valid pixel along the direction decides
    foot = best_q >= 0
    if foot.sum() < 10:
        return None
    fy, fx = np.nonzero(foot)
    ang = np.arctan2(gy, gx) + 0.5 * np.pi  # along the boundary
    lines_local = _lines(foot, ang, np.ones((h, w)), max(3, int(round(g.line_half_length / footprint)) // 2))
    pix = fy * w + fx
    order = np.full(h * w, -1, dtype=np.int64)
    order[pix] = np.arange(len(pix))
    q = flat[best_q[fy, fx]].astype(np.float64)
    hq = (q - c) @ n
    return FootMarks(lines=[order[f] for f in lines_local], pixels=(fy + sy.start) * w0 + (fx + sx.start),
                     partner=q - hq[:, None] * n, height=hq, base=flat[pix].astype(np.float64), plane=(c, n),
                     sigma=sigma, footprint=footprint)
