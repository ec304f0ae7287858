"""Branch 2, steps 6-7: the interface edge of each half, the rim that faces the other half.

Candidates are the points ``p`` of half A near half B; with ``q`` the nearest point
of half B, ``u = (q - p) / |q - p|`` points across the joint. ``p`` is on the
interface edge when

- ``|q - p| <= max_gap``: the other half is near;
- ``n_p . u < cos(max_normal_angle)``: ``p`` is not on a cut face seen through the
  gap (cut-face normals point across the joint);
- ``shift_p . u <= 0.25 |shift_p|`` where ``|shift_p| > 0.2 r`` (an edge): the paper's
  classifier: the centroid of ``p``'s neighbours on its own half lies inside that
  half, away from the other one;
- ``|ray_p . u| < cos(occlusion_angle)``: the other half is not straight behind or in
  front of ``p`` along the camera ray (that would make ``p`` an occlusion boundary, not an
  edge across the joint). The cone is narrow (18 degrees): where one half hides the
  other's rim, the occluding half's own rim has the hidden half behind it at a slant,
  and it is the only rim there is of that stretch of the seam.

A stereo camera's median filter (and its matcher's window) blends the rim into the gap:
the pixels just past a rim take depths between the half's surface and what the gap shows
behind it, and they lie nearer the other half than the rim does. :func:`drop_fill` removes
the candidates that lie behind their own half's surface, extrapolated from the pixels
inwards of them, by more than the frame's noise allows (the fill, not the rim).

Of these, :func:`rim_proper` keeps the rim: the points that come locally closest to
the other half. Candidates of A and B that are each other's nearest candidate across the joint
are pairs: their midpoint is a centre-line sample and their distance the local
gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.kernels import nearest_neighbor



@dataclass
class RimCandidates:
    """Rim points of one half that face the other: ``points (m, 3)``, ``pixels (m,)``,
    ``normals (m, 3)`` (NaN unknown), ``across (m, 3)`` unit directions to the other half,
    ``distance (m,)`` to the other half."""

    points: np.ndarray
    pixels: np.ndarray
    normals: np.ndarray
    across: np.ndarray
    distance: np.ndarray


@dataclass
class Pairs:
    """Mutual nearest rim candidates across the joint: indices into A's and B's candidates."""

    a: np.ndarray
    b: np.ndarray
    centres: np.ndarray
    gaps: np.ndarray


def shift_radius(params, footprint: float) -> float:
    """The centroid-shift radius (m): ``interface.search_radius``, or four pixel footprints
    within 6-15 mm."""
    return params.interface.search_radius or float(np.clip(4.0 * footprint, 0.006, 0.015))


def rim_candidates(part, other, found, normals_flat: np.ndarray, params, radius: float) -> RimCandidates:
    """The candidates of ``part`` facing ``other`` from ``found``, its side of the facing search
    (:class:`~weldseam.kernels.facing_search.FacingSearch` against ``other``, across
    ``interface.max_gap``, along ``radius``): the tests of the module docstring."""
    near = np.flatnonzero(found.index >= 0)
    pix, p, d = part.pixels[near], part.points[near], found.distance[near]
    q = other.points[found.index[near]]
    u = q - p
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
    n = normals_flat[pix]
    n_ok = np.isfinite(n).all(axis=1)
    cos_max = np.cos(np.radians(params.interface.max_normal_angle))
    facing = np.where(n_ok, (n * u).sum(1) >= cos_max, False)
    shift = found.shift[near]
    # Only where the neighbourhood is one-sided (|shift| > 0.2 r, an edge) does the shift
    # have a direction worth testing.
    shift_norm = np.linalg.norm(shift, axis=1)
    toward = ((shift * u).sum(1) > 0.25 * shift_norm) & (shift_norm > 0.2 * radius)
    ray = p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-9)
    behind = np.abs((ray * u).sum(1)) > np.cos(np.radians(params.interface.occlusion_angle))
    keep = ~facing & ~toward & ~behind
    return RimCandidates(points=p[keep], pixels=pix[keep], normals=np.where(n_ok[keep, None], n[keep], np.nan),
                         across=u[keep], distance=d[keep])


def drop_fill(cand: RimCandidates, points: np.ndarray, own: np.ndarray, camera, noise_k: float,
              sigmas: float, reach: int) -> RimCandidates:
    """The candidates that lie on their own half's surface: without the gap's fill.

    ``points (H, W, 3)`` the organized cloud the candidates' ``pixels`` index, ``own (H, W)``
    the half's pixels, ``camera`` ``(fx, fy, cx, cy)`` of that image. For each candidate the
    pixels 2 .. ``reach`` steps inwards (away from the other half, along the image direction
    of ``across``) on its own half give the surface: inverse depth is affine in the image over
    a plane, so a line fitted to ``1 / z`` against the step, extrapolated to step 0, is the
    depth the surface would have at the candidate's pixel. A candidate deeper than that by
    more than ``sigmas`` noise sigmas (``sigma = noise_k z^2``) is fill: a pixel the sensor
    blended with what the gap shows behind it. The others move along their camera rays onto the
    surface, by at most that many sigmas. Candidates with fewer than 4 inward pixels are
    kept (nothing to test them against), and so is every candidate when the test would leave
    fewer than 3. ``sigmas`` 0 or no ``camera`` keeps every candidate.
    """
    n = len(cand.points)
    if sigmas <= 0 or camera is None or n == 0 or reach < 5 or noise_k <= 0:
        return cand
    fx, fy, cx, cy = camera
    h, w = own.shape
    y, x = np.divmod(cand.pixels, w)
    p = cand.points.astype(np.float64)
    z = np.maximum(p[:, 2], 1e-6)
    q = p + 0.01 * cand.across
    qz = np.maximum(q[:, 2], 1e-6)
    du = q[:, 0] / qz * fx - p[:, 0] / z * fx
    dv = q[:, 1] / qz * fy - p[:, 1] / z * fy
    norm = np.maximum(np.hypot(du, dv), 1e-9)
    du, dv = du / norm, dv / norm
    s0 = s1 = s2 = sy = sty = 0.0
    for t in range(2, reach + 1):
        yy = np.rint(y - t * dv).astype(np.int64)
        xx = np.rint(x - t * du).astype(np.int64)
        inside = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
        yy, xx = np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)
        zt = points[yy, xx, 2].astype(np.float64)
        ok = inside & own[yy, xx] & np.isfinite(zt) & (zt > 0)
        inv = np.where(ok, 1.0 / np.where(ok, zt, 1.0), 0.0)
        k = ok.astype(np.float64)
        s0, s1, s2 = s0 + k, s1 + k * t, s2 + k * t * t
        sy, sty = sy + inv, sty + inv * t
    det = s0 * s2 - s1 * s1
    tested = (s0 >= 4) & (det > 0)
    slope = np.where(tested, (s0 * sty - s1 * sy) / np.where(tested, det, 1.0), 0.0)
    inv0 = np.where(tested, (sy - slope * s1) / np.maximum(s0, 1.0), 0.0)
    tested &= inv0 > 0
    surface = 1.0 / np.where(tested, inv0, 1.0)
    fill = tested & (z - surface > sigmas * noise_k * z * z)
    if n - int(fill.sum()) < 3:
        return cand
    keep = ~fill
    # The rest move along their rays towards it, by at most those sigmas (what the noise allows a
    # measured depth to be off): the rim's pixel says where it is across the joint, its surface (a
    # fit over several pixels, not one blended, noisy depth) how deep. Where the line does not
    # follow the surface (grazing or strongly curved), the point moves no farther than the noise.
    snap = tested & ~fill
    limit = sigmas * noise_k * z * z
    target = z + np.clip(surface - z, -limit, limit)
    pts = np.where(snap[:, None], p * (target / z)[:, None], p).astype(cand.points.dtype)
    return RimCandidates(points=pts[keep], pixels=cand.pixels[keep], normals=cand.normals[keep],
                         across=cand.across[keep], distance=cand.distance[keep])


def mutual_pairs(ca: RimCandidates, cb: RimCandidates, max_gap: float, slack: float,
                 device: str | None) -> Pairs:
    """Pairs (a, b) where b is a's nearest candidate and a lies within ``slack`` of b's nearest."""
    empty = Pairs(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros(0))
    if len(ca.points) == 0 or len(cb.points) == 0:
        return empty
    dab, iab = nearest_neighbor(ca.points, cb.points, max_gap, device=device)
    dba, iba = nearest_neighbor(cb.points, ca.points, max_gap, device=device)
    a = np.flatnonzero(np.isfinite(dab))
    b = iab[a]
    # Mutual up to slack: a's partner b has its own nearest A candidate about as near.
    ok = dab[a] <= dba[b] + slack
    a, b = a[ok], b[ok]
    # ... and from B's side, so that a one-sided stretch pairs with its true opposite.
    b2 = np.flatnonzero(np.isfinite(dba))
    a2 = iba[b2]
    ok2 = dba[b2] <= dab[a2] + slack
    a = np.concatenate([a, a2[ok2]])
    b = np.concatenate([b, b2[ok2]])
    if len(a) == 0:
        return empty
    key = np.unique(a * (len(cb.points) + 1) + b)
    a, b = key // (len(cb.points) + 1), key % (len(cb.points) + 1)
    pa, pb = ca.points[a], cb.points[b]
    return Pairs(a=a, b=b, centres=0.5 * (pa + pb), gaps=np.linalg.norm(pa - pb, axis=1))


def rim_proper(cand: RimCandidates, radius: float, slack: float) -> RimCandidates:
    """The candidates that come locally closest to the other half.

    Around each candidate (on its own half) the nearest approach to the other
    half is ``m``; the candidate stays if its own distance is at most ``m + slack``.
    This keeps the rim row and drops the rows behind it, and the silhouette next
    to the joint's ends, whatever the (possibly varying) gap. "Around" is the
    3 x 3 x 3 block of cells of edge ``0.8 radius`` holding the candidate: a box
    reaching between 0.8 and 1.6 ``radius`` either way, found by sorting, not by
    comparing every pair.
    """
    n = len(cand.points)
    if n == 0:
        return cand
    cell = 0.8 * radius
    ijk = np.floor(cand.points / cell).astype(np.int64)
    ijk -= ijk.min(axis=0) - 1
    dims = ijk.max(axis=0) + 2
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    cells, inverse = np.unique(key, return_inverse=True)
    cell_min = np.full(len(cells), np.inf)
    np.minimum.at(cell_min, inverse, cand.distance)
    local_min = np.full(n, np.inf)
    last = len(cells) - 1
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            # The cells dz = -1, 0, +1 of a column have consecutive keys: one search finds the
            # first, the next two occupied cells (if any) are the only candidates for the others.
            k = key + (dx * dims[1] + dy) * dims[2] - 1
            start = np.searchsorted(cells, k)
            for dz in range(3):
                pos = np.minimum(start + dz, last)
                hit = cells[pos] - k <= 2
                hit &= cells[pos] >= k
                local_min = np.where(hit, np.minimum(local_min, cell_min[pos]), local_min)
    keep = cand.distance <= local_min + slack
    return RimCandidates(points=cand.points[keep], pixels=cand.pixels[keep], normals=cand.normals[keep],
                         across=cand.across[keep], distance=cand.distance[keep])
