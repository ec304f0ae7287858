"""Beyond the paper, step 8: the weld path, the joint's centre line as one ordered polyline.

1. Centre samples: each interface point paired with the nearest interface point
   of the other half gives their midpoint; an unpaired point (the other edge is
   hidden) is moved half the measured gap across the joint, in its own tangent
   plane.
2. Order: the samples, thinned on a grid of ``max(2 spacing, 2 mm)``, span a minimum
   spanning tree (:mod:`weldseam.kernels.spanning_tree`); edges longer than ``max_bridge``
   split it; the longest branch of the largest piece is the seam's backbone.
3. Fit: samples are projected onto the backbone (arc length ``t``) and fitted by a
   Gaussian-weighted local line along ``t`` (``smoothing``), outliers beyond
   ``outlier_distance`` dropped and the fit repeated, then resampled every
   ``spacing``.
4. Torch direction: the normalised bisector of both halves' mean surface normals
   beside each path sample, in an annulus past the rim rows (``path.torch_skip_px``,
   ``path.torch_ring``): the rims' own normals come from windows that straddle the gap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.kernels import minimum_spanning_tree, nearest_neighbor, ring_mean, voxel_downsample


WINDOW_SIGMAS = 12.0   # beyond, a centre's weight in a path sample's local line is below exp(-72) of a nearer one
MIN_TORCH_NORMALS = 5  # normals beside a path sample that make its side's mean


@dataclass(frozen=True)
class SurfaceSamples:
    """Points (n, 3) of one side of the joint and their normals (n, 3), NaN unknown."""

    points: np.ndarray
    normals: np.ndarray


def seam_centres(ca, cb, pairs, device: str | None, max_ray_cos: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Centre-line samples (n, 3) and the local gap at each (n,).

    Pairs give their midpoints and distances. A candidate without a partner (its
    opposite rim is hidden) moves across the joint, within its own tangent plane,
    by half the gap of the nearest pair (or of all candidates when none paired);
    except where the other half lies nearly along its camera ray (``|ray . u| >
    max_ray_cos``): then the direction to the other half is mostly out of the surface,
    its projection into the tangent plane says little about where across the joint is,
    and the candidate gives no sample.
    """
    centres = [pairs.centres]
    gaps = [pairs.gaps]
    global_gap = float(np.median(pairs.gaps)) if len(pairs.gaps) else float(
        np.median(np.concatenate([ca.distance, cb.distance]))) if len(ca.distance) + len(cb.distance) else 0.0
    for cand, used in ((ca, pairs.a), (cb, pairs.b)):
        free = np.ones(len(cand.points), dtype=bool)
        free[used] = False
        ray = cand.points / np.maximum(np.linalg.norm(cand.points, axis=1, keepdims=True), 1e-12)
        free &= np.abs((ray * cand.across).sum(1)) <= max_ray_cos
        if not free.any():
            continue
        p = cand.points[free]
        if len(pairs.centres):
            _, k = nearest_neighbor(p, pairs.centres, 1.0, device=device)
            g = np.where(k >= 0, pairs.gaps[np.maximum(k, 0)], global_gap)
        else:
            g = np.full(len(p), global_gap)
        g = np.minimum(g, cand.distance[free])
        u = cand.across[free].copy()
        n = np.nan_to_num(cand.normals[free])
        u -= (u * n).sum(1, keepdims=True) * n
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-9)
        centres.append(p + 0.5 * g[:, None] * u)
        gaps.append(g)
    return np.concatenate(centres), np.concatenate(gaps)


def gap_along(path: np.ndarray, centres: np.ndarray, gaps: np.ndarray, device: str | None,
              radius: float = 0.006) -> np.ndarray:
    """Local gap (K,) at each path sample: the median gap of the centre samples within
    ``radius`` of it (the nearest sample's gap where the pairing table would be too large,
    the overall median where none is near)."""
    out = np.full(len(path), float(np.median(gaps)) if len(gaps) else 0.0)
    if len(centres) == 0 or len(path) == 0:
        return out
    if len(path) * len(centres) >= 4e6:
        _, k = nearest_neighbor(path, centres, 1.0, device=device)
        return np.where(k >= 0, gaps[np.maximum(k, 0)], out)
    d2 = sum((path[:, None, c] - centres[None, :, c]) ** 2 for c in range(3))
    row, col = np.nonzero(d2 <= radius * radius)
    if len(row):
        # Each sample's median from its near gaps sorted within the row (np.nanmedian over a
        # NaN-padded table is the same number, at ~40x the cost: it masks every row).
        near_gaps = gaps[col]
        order = np.lexsort((near_gaps, row))
        vals = near_gaps[order]
        rows, start, count = np.unique(row[order], return_index=True, return_counts=True)
        out[rows] = 0.5 * (vals[start + (count - 1) // 2] + vals[start + count // 2])
    return out


def select_on_path(cand, path: np.ndarray, local_gap: np.ndarray, band: float, device: str | None
                   ) -> np.ndarray:
    """Rim points that lie along the weld path: within half the local gap plus ``band``."""
    if len(cand.points) == 0 or len(path) < 2:
        return np.zeros(len(cand.points), dtype=bool)
    reach = float(local_gap.max()) / 2 + band
    d, k = nearest_neighbor(cand.points, path, reach, device=device)
    ok = (k >= 0)
    return ok & (d <= 0.5 * local_gap[np.maximum(k, 0)] + band)


def _tree_far(adj: list[list[tuple[int, float]]], start: int) -> tuple[np.ndarray, np.ndarray]:
    dist = np.full(len(adj), np.inf)
    prev = np.full(len(adj), -1)
    dist[start] = 0.0
    stack = [start]
    while stack:
        k = stack.pop()
        for j, w in adj[k]:
            if dist[j] == np.inf:
                dist[j] = dist[k] + w
                prev[j] = k
                stack.append(j)
    return dist, prev


def backbone(nodes: np.ndarray, max_bridge: float, device: str | None = "cpu") -> tuple[np.ndarray, int]:
    """Ordered node indices of the longest branch of the largest MST piece; and the piece count."""
    m = len(nodes)
    if m < 2:
        return np.arange(m), m
    parent, length = minimum_spanning_tree(nodes, device=device)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(m)]
    for k in range(m):
        p = parent[k]
        if p >= 0 and length[k] <= max_bridge:
            adj[k].append((p, length[k]))
            adj[p].append((k, length[k]))
    # Pieces of the forest; the one with the longest diameter wins.
    comp = np.full(m, -1)
    n_comp = 0
    best = (-1.0, None)
    for s in range(m):
        if comp[s] >= 0:
            continue
        dist, _ = _tree_far(adj, s)
        members = np.flatnonzero(np.isfinite(dist))
        comp[members] = n_comp
        n_comp += 1
        a = members[np.argmax(dist[members])]
        da, prev = _tree_far(adj, a)
        b = members[np.argmax(da[members])]
        if da[b] > best[0]:
            chain = [b]
            while chain[-1] != a:
                chain.append(prev[chain[-1]])
            best = (da[b], np.array(chain[::-1]))
    pieces = int(sum(1 for c in range(n_comp) if (comp == c).sum() >= 3))
    return best[1], max(pieces, 1)


def _project(samples: np.ndarray, poly: np.ndarray, reach: float, device: str | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Arc length of each sample's projection on ``poly`` and its distance to it.

    The projection is onto the segments either side of the sample's nearest vertex
    (the nearest segment unless the curve folds back on itself within a segment's
    length, which a smoothed weld path does not). Samples with no vertex within
    ``reach`` plus the longest segment get distance ``inf`` (and arc length 0).
    """
    a, b = poly[:-1], poly[1:]
    ab = b - a
    seg_len = np.linalg.norm(ab, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    L2 = np.maximum(seg_len ** 2, 1e-18)
    _, v = nearest_neighbor(samples, poly, reach + float(seg_len.max()), device=device)
    found = v >= 0
    t_out = np.zeros(len(samples))
    d_out = np.full(len(samples), np.inf)
    if not found.any():
        return t_out, d_out
    p = samples[found]
    best_d = np.full(len(p), np.inf)
    best_t = np.zeros(len(p))
    for seg in (np.maximum(v[found] - 1, 0), np.minimum(v[found], len(seg_len) - 1)):
        u = np.clip(((p - a[seg]) * ab[seg]).sum(1) / L2[seg], 0.0, 1.0)
        d = np.linalg.norm(p - (a[seg] + u[:, None] * ab[seg]), axis=1)
        better = d < best_d
        best_d = np.where(better, d, best_d)
        best_t = np.where(better, cum[seg] + u * seg_len[seg], best_t)
    t_out[found] = best_t
    d_out[found] = best_d
    return t_out, d_out


def _local_linear(samples: np.ndarray, t: np.ndarray, weights: np.ndarray, grid: np.ndarray,
                  sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-weighted local linear fit of ``samples(t)`` at each ``grid`` point.

    A local line, unlike a local mean, does not pull the curve's ends inwards.
    Returns the curve (G, 3) and the total weight behind each point (G,).
    """
    # Each chunk of the grid sums over the samples within WINDOW_SIGMAS of it (t sorted), not over all of
    # them: the others' weights vanish beside a nearer sample's (the same fit to double precision); a grid
    # point with no sample within reach is fitted to all, as before. Few samples: one pass over all.
    order = np.argsort(t, kind="stable")
    t, weights, samples = t[order], weights[order], samples[order]

    def fit(g: np.ndarray, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
        dt = t[None, lo:hi] - g[:, None]
        w = weights[None, lo:hi] * np.exp(-0.5 * (dt / sigma) ** 2)
        wdt = w * dt
        s0, s1, s2 = w.sum(1), wdt.sum(1), (wdt * dt).sum(1)
        det = s0 * s2 - s1 * s1
        m0 = w @ samples[lo:hi]
        m1 = wdt @ samples[lo:hi]
        ok = det > 1e-12 * np.maximum(s0, 1e-30) ** 2
        a = np.where(ok[:, None], (s2[:, None] * m0 - s1[:, None] * m1) / np.where(ok, det, 1.0)[:, None],
                     m0 / np.maximum(s0, 1e-30)[:, None])
        return a, s0

    if len(t) <= 512:
        return fit(grid, 0, len(t))
    out = np.empty((len(grid), 3))
    support = np.empty(len(grid))
    for s in range(0, len(grid), 32):
        g = grid[s:s + 32]
        lo, hi = np.searchsorted(t, [g.min() - WINDOW_SIGMAS * sigma, g.max() + WINDOW_SIGMAS * sigma])
        out[s:s + 32], support[s:s + 32] = fit(g, int(lo), int(hi))
    alone = np.flatnonzero(support <= 0)
    if len(alone):
        out[alone], support[alone] = fit(grid[alone], 0, len(t))
    return out, support


def _resample(poly: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] <= 0:
        return poly[:1]
    s = np.arange(0.0, cum[-1] + 1e-9, spacing)
    return np.stack([np.interp(s, cum, poly[:, c]) for c in range(3)], axis=1)


def fit_path(centres: np.ndarray, params, device: str | None, weights: np.ndarray | None = None
             ) -> tuple[np.ndarray, int]:
    """Ordered, smoothed, resampled centre line (K, 3) through ``centres``; and the piece count.

    A principal curve: the MST backbone is the first guess; the samples are then
    projected onto the curve and the curve refitted (local linear, Gaussian
    ``smoothing``) three times, dropping samples farther than
    ``outlier_distance`` in the last rounds; finally resampled every ``spacing``.
    """
    spacing = params.path.spacing
    sigma = params.path.smoothing
    weights = np.ones(len(centres)) if weights is None else weights
    thin = voxel_downsample(centres.astype(np.float32), leaf_size=max(2.0 * spacing, 0.002),
                            device=device).centroids.astype(np.float64)
    if len(thin) > 2000:  # keep the O(m^2) tree small
        thin = voxel_downsample(centres.astype(np.float32), leaf_size=0.004, device=device
                                ).centroids.astype(np.float64)
    chain, pieces = backbone(thin, params.path.max_bridge, device)
    if chain is None or len(chain) < 2:
        return np.zeros((0, 3)), 0
    poly = thin[chain]
    gate = max(2.0 * params.path.outlier_distance, 0.008)
    for it in range(4):
        limit = gate if it < 2 else params.path.outlier_distance
        t, d = _project(centres, poly, limit, device)
        keep = d <= limit
        # Samples beyond the ends project onto them; keep them only if they continue the curve.
        if keep.sum() < 3:
            return np.zeros((0, 3)), 0
        tk, ck, wk = t[keep], centres[keep], weights[keep]
        grid = np.arange(tk.min(), tk.max() + 0.5 * spacing, spacing)
        curve, support = _local_linear(ck, tk, wk, grid, sigma)
        # Bridge only short unsupported stretches: cut the curve where support vanishes.
        alive = support > 0.3 * np.median(support)
        if alive.sum() < 2:
            return np.zeros((0, 3)), 0
        idx = np.flatnonzero(alive)
        poly = curve[idx[0]:idx[-1] + 1]
    return _resample(poly, spacing), pieces


def trim_to_pairs(path: np.ndarray, pair_centres: np.ndarray, device: str | None, near: float = 0.003,
                  extend: float = 0.0) -> np.ndarray:
    """Cut the path's ends back to where both rims were seen (plus ``extend`` metres).

    Beyond the last pair the path rests on one rim offset by half a gap: that is
    where an occluding half hides the joint and the path drifts along its contour.
    A path with hardly any pairs (one rim seen all along) stays as it is.
    """
    if len(pair_centres) < 5 or len(path) < 2:
        return path
    d, _ = nearest_neighbor(path, pair_centres, near, device=device)
    supported = np.flatnonzero(np.isfinite(d))
    if len(supported) < 2:
        return path
    spacing = float(np.linalg.norm(path[1] - path[0])) or 0.001
    pad = int(round(extend / spacing))
    lo, hi = max(int(supported[0]) - pad, 0), min(int(supported[-1]) + pad + 1, len(path))
    return path[lo:hi]


def unit_tangents(path: np.ndarray) -> np.ndarray:
    """Unit tangents (K, 3) of ``path (K, 3)`` by central differences (zero for one sample)."""
    t = np.gradient(path, axis=0) if len(path) > 1 else np.zeros_like(path)
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)


def along_surface(path: np.ndarray, torch: np.ndarray, max_angle_deg: float, half_window: int = 5) -> slice:
    """The longest stretch of ``path (K, 3)`` that runs in the surface whose normals are ``torch (K, 3)``:
    where ``|t_k . n_k|`` (``t_k`` the unit tangent), its median over ``2 half_window + 1``
    samples, stays within ``sin(max_angle_deg)``. A weld seam lies in the surface by definition;
    a path end that dives into the material (rims paired across an inner edge or a cut face
    seen through the gap) turns out of it. The whole path when every sample stays in the surface;
    an empty slice when none does."""
    if len(path) < 3:
        return slice(0, len(path))
    off = np.abs((unit_tangents(path) * torch).sum(1))
    padded = np.pad(off, half_window, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half_window + 1)
    ok = np.median(windows, axis=1) <= np.sin(np.radians(max_angle_deg))
    if ok.all():
        return slice(0, len(path))
    # The longest run of samples in the surface.
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
    if len(edges) == 0:
        return slice(0, 0)
    starts, ends = edges[0::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    return slice(int(starts[k]), int(ends[k]))


def torch_annulus(params, beyond: float, footprint: float) -> tuple[float, float]:
    """``(inner, outer)`` radii (m) of the torch directions' annulus around the path:
    ``path.torch_skip_px`` pixel footprints past ``beyond`` (half the gap; 0 for a contact
    line), ``path.torch_ring`` wide (at least two pixels)."""
    inner = beyond + params.path.torch_skip_px * footprint
    return inner, inner + max(params.path.torch_ring, 2.0 * footprint)


def across_line(path: np.ndarray) -> np.ndarray:
    """``t_k x p_k`` (K, 3), not normalized, at each sample ``p_k`` of a line ``path (K, 3)`` with
    tangent ``t_k``: across the line as a camera at the origin sees it (perpendicular to the line
    and to the ray to it). The sign convention of "the side of a line" (:func:`either_side`,
    :func:`foot_torch`, ``_contact``'s ``open_side``)."""
    tangent = np.gradient(path, axis=0) if len(path) > 1 else np.zeros_like(path)
    return np.cross(tangent, path)


def either_side(path: np.ndarray, points: np.ndarray, normals: np.ndarray, reach: float, device: str | None
                ) -> tuple[SurfaceSamples, SurfaceSamples]:
    """The surface samples ``points (n, 3)``, ``normals (n, 3)`` within ``reach`` of a line
    ``path (K, 3)`` split by the side of it they lie on as a camera at the origin sees the line:
    the sign of ``(q - p_k) . (t_k x p_k)`` at the nearest path sample ``p_k`` (tangent ``t_k``).
    A contact line has a surface on each side (a fillet's two faces, a lap's two plates)."""
    _, k = nearest_neighbor(points, path, reach, device=device)
    near = k >= 0
    q, nrm, k = points[near], normals[near], k[near]
    right = ((q - path[k]) * across_line(path)[k]).sum(1) > 0
    return SurfaceSamples(q[right], nrm[right]), SurfaceSamples(q[~right], nrm[~right])


def step_torch(path: np.ndarray, side_a: SurfaceSamples, side_b: SurfaceSamples, inner: float, outer: float,
               device: str | None) -> np.ndarray:
    """Torch directions (K, 3) along a lap joint's step: 45 deg between the lower plate's normal
    ``n`` and the upper plate's edge face, whose outward normal is ``u``, the direction across
    the line in the lower plate's plane towards the lower plate: ``(n + u) / |n + u|``.

    ``side_a``, ``side_b``: the surfaces either side of the line (:func:`either_side`); the
    lower plate is the side whose points lie lower along the plates' normal. The edge face
    itself is a few pixels at most (a plate's thickness), so its normal is built, not measured."""
    normal = [torch_directions(path, side, side, inner, outer, device) for side in (side_a, side_b)]
    both = normal[0] + normal[1]
    up = both / np.maximum(np.linalg.norm(both, axis=1, keepdims=True), 1e-9)
    tangent = np.gradient(path, axis=0) if len(path) > 1 else np.zeros_like(path)
    across = np.cross(tangent, up)
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-9)
    if not (len(side_a.points) and len(side_b.points)):
        return up
    height, side_of = [], []
    for side in (side_a, side_b):
        _, k = nearest_neighbor(side.points, path, outer, device=device)
        near = k >= 0
        d = side.points[near] - path[k[near]]
        height.append(float(np.median((d * up[k[near]]).sum(1))) if near.any() else np.nan)
        side_of.append(float(np.median((d * across[k[near]]).sum(1))) if near.any() else np.nan)
    if not np.isfinite(height).all():
        return up
    lower = int(np.argmin(height))
    out = normal[lower] + np.sign(side_of[lower]) * across
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)


def foot_torch(path: np.ndarray, plane: SurfaceSamples, open_side: int, inner: float, outer: float,
               device: str | None) -> np.ndarray:
    """Torch directions (K, 3) along the foot of a surface standing on a plane whose face the
    camera does not see (``_contact._foot_line``): the bisector of the plane's mean normal ``n``
    and the face's normal ``f``.

    The face is unseen because the camera sees it at grazing incidence: it holds the ray ``p``
    to the line as well as the line's tangent ``t``, so ``f`` is ``t x p`` (unit), turned
    towards the plane's side (``open_side``, +1 along ``t x p``): a web standing square on a
    plate seen from above, ``f`` is horizontal and the torch 45 degrees between plate and web.
    ``plane``: the plane's side of the line (:func:`either_side`)."""
    n = torch_directions(path, plane, plane, inner, outer, device)
    face = open_side * across_line(path)
    face /= np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-12)
    out = n + face
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)


def torch_directions(path: np.ndarray, side_a, side_b, inner: float, outer: float, device: str | None
                     ) -> np.ndarray:
    """Unit bisector of both sides' mean surface normals beside each path sample, (K, 3).

    ``side_a``, ``side_b``: :class:`SurfaceSamples` of the two halves (their points and
    normals, NaN unknown; the same samples twice for a contact line). A side's normal at a
    sample is the mean of its normals between ``inner`` and ``outer`` metres of it
    (:func:`weldseam.kernels.ring_mean`): the caller puts ``inner`` past the rim rows,
    whose normals come from windows that straddle the gap's edge (on the simulated frames
    17-33 deg off the surface's, where the halves' own are 4-6 deg off), and ``outer`` a
    few pixels beyond. Fewer than ``MIN_TORCH_NORMALS`` normals there give none.
    """
    def side_mean(e: SurfaceSamples) -> np.ndarray:
        ok = np.isfinite(e.normals).all(1)
        m = np.full((len(path), 3), np.nan)
        if ok.any():
            count, mean = ring_mean(path, e.points[ok], e.normals[ok], inner, outer, device=device)
            enough = count >= MIN_TORCH_NORMALS
            m[enough] = mean[enough]
        return m

    a = side_mean(side_a)
    b = a if side_b is side_a else side_mean(side_b)  # one surface: its mean once
    both = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    out = np.where(both[:, None], a + b, np.where(np.isfinite(a).all(1, keepdims=True), a, b))
    # Samples with no normal near them take the nearest sample's along the path.
    have = np.isfinite(out).all(1)
    if have.any() and not have.all():
        idx = np.flatnonzero(have)
        nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(out))), 0, len(idx) - 1)]
        prev = idx[np.clip(np.searchsorted(idx, np.arange(len(out))) - 1, 0, len(idx) - 1)]
        pick = np.where(np.abs(prev - np.arange(len(out))) < np.abs(nearest - np.arange(len(out))), prev, nearest)
        out[~have] = out[pick[~have]]
    out = np.nan_to_num(out)
    # Smooth along the path (the normals of single points are noisy).
    k = 7
    if len(out) > k:
        kernel = np.ones(k) / k
        out = np.stack([np.convolve(np.pad(out[:, c], k // 2, mode="edge"), kernel, mode="valid")
                        for c in range(3)], axis=1)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    fallback = np.array([0.0, 0.0, -1.0])  # towards the camera
    return np.where(norm > 1e-6, out / np.maximum(norm, 1e-9), fallback)
