"""Find the hexagonal calibration plate in an organized depth frame.

The plate is a regular hexagon of known circumradius ``R`` held by the robot,
its face centre at the tool centre point. Detection:

1. **Candidates.** Depth-continuous blobs of the organized frame (organized
   connected components, ``weldseam.kernels``); blobs far larger than the plate
   could look at their range are skipped.
2. **Plane.** RANSAC plane per candidate (``weldseam.kernels.fit_plane``), then
   a least-squares refit on the inliers; the plate is the candidate whose
   inlier area is nearest the hexagon's (``3 sqrt(3)/2 R^2``).
3. **Centre.** Each inlier pixel's ray is intersected with the fitted plane
   (removing the per-pixel depth noise) and weighted by the area its footprint
   covers on the plane, ``dA = z^3 / (fx fy d)`` (``d``: the plane's distance
   from the camera). Pixels sample a tilted plate densely where it is near and
   sparsely where it is far; the plain mean of the points is pulled towards
   the near side by about ``3 sin(tilt) R^2 / (4 z)`` (0.7 mm for R = 60 mm,
   30 deg, 1 m). The area-weighted mean is the hexagon's true centroid up to
   pixel quantisation of its outline.
4. **Refusals.** A plate that touches the image border, whose outline borders
   something nearer the camera (an occluder), whose area is short of the
   hexagon's (partly seen), with too few points, or seen too obliquely is
   rejected with the reason: any of these moves the centroid off the TCP.

Quality figures: inlier RMS (mm), point count, completeness (seen area over the
hexagon's), occluded share of the outline, range and tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from weldseam.cloud import CameraIntrinsics, Frame
from weldseam.cloud.pixels import dilate
from weldseam.errors import InputError


MIN_BLOB_PIXELS = 30   # smaller blobs are noise, not candidates (a plate too small to use is refused by name)


@dataclass(frozen=True)
class HexagonTarget:
    """The calibration plate: a regular hexagon, ``circumradius`` metres centre to corner.

    ``thickness`` (metres) is how far the plate's body reaches behind its face:
    at a tilt the camera sees that much of the side faces on one side, which
    moves the seen outline's centroid; detection corrects for it.
    """

    circumradius: float = 0.06
    thickness: float = 0.005

    def __post_init__(self) -> None:
        if not (np.isfinite(self.circumradius) and self.circumradius > 0):
            raise InputError(f"target: circumradius must be positive, got {self.circumradius}")
        if not (np.isfinite(self.thickness) and 0 <= self.thickness < self.circumradius):
            raise InputError(f"target: thickness must be >= 0 and below the circumradius, got {self.thickness}")

    @property
    def area(self) -> float:
        return 1.5 * math.sqrt(3.0) * self.circumradius ** 2

    def corners(self, rotation: float = 0.0) -> np.ndarray:
        """(6,2) corners in the plate's own frame, metres."""
        a = rotation + np.arange(6) * (math.pi / 3)
        return self.circumradius * np.column_stack([np.cos(a), np.sin(a)])


@dataclass(frozen=True)
class DetectionParams:
    """Parameters of :func:`detect_target` (metres, degrees, pixels).

    join_distance, join_depth_factor: neighbouring pixels closer than
        ``join_distance + join_depth_factor * z`` belong to one blob (organized
        connected components), defaults 0.01 m and 0.01 m/m: a plate tilted 60 deg
        at 1.2 m has 7 mm between pixels, its gap to anything behind it is larger.
    distance_threshold: RANSAC inlier distance (PCL ``setDistanceThreshold``), 0.006:
        about 3 sigma of a Kinect v2's depth noise at 1.2 m.
    ransac_iterations: RANSAC hypotheses per candidate (PCL ``setMaxIterations``), 200.
    refit_sigmas: after the least-squares refit, inliers are points within this
        many RMS of the plane, 3.0.
    min_points: fewer plate pixels than this is a rejection, 150.
    min_completeness: seen area / hexagon area below this is "partly seen", 0.9.
    max_completeness: above this the blob is not the plate alone, 1.15.
    max_occluded: share of the outline bordering something nearer, 0.02.
    occluder_gap: how much nearer than the plate a neighbour must be to occlude it, 0.01.
    border_margin: plate pixels this close to the image edge mean "cut by the border", 2 px.
    max_tilt_deg: angle between the plate normal and the viewing ray, 65.
    seed: RANSAC seed (detections are reproducible), 0.
    """

    join_distance: float = 0.01
    join_depth_factor: float = 0.01
    distance_threshold: float = 0.006
    ransac_iterations: int = 200
    refit_sigmas: float = 3.0
    min_points: int = 150
    min_completeness: float = 0.9
    max_completeness: float = 1.15
    max_occluded: float = 0.02
    occluder_gap: float = 0.01
    border_margin: int = 2
    max_tilt_deg: float = 65.0
    seed: int = 0
    # (Rows shaped like the seam stages' in weldseam.seam.params: other parameters, other
    # defaults; the likeness is the dataclass format, not shared logic.)


@dataclass(frozen=True)
class TargetDetection:
    """Result of :func:`detect_target`.

    ok: True when the plate was found and passed every check; otherwise ``reason``
    says why not (``centroid`` may still be set for a plate that was found but refused).
    centroid: (3,) area-weighted plate centre in the camera frame, metres.
    normal: (3,) unit plate normal, pointing towards the camera.
    quality: figures (see module docstring); mask: (H, W) bool plate pixels.
    """

    ok: bool
    reason: str | None = None
    centroid: np.ndarray | None = None
    normal: np.ndarray | None = None
    quality: dict[str, Any] = field(default_factory=dict)
    mask: np.ndarray | None = None


def detect_target(frame: Frame, target: HexagonTarget = HexagonTarget(),
                  params: DetectionParams = DetectionParams(), device: str | None = "cpu") -> TargetDetection:
    """Find ``target`` in an organized ``frame`` (with intrinsics); see the module docstring."""
    if not frame.organized:
        raise InputError("target detection needs an organized cloud (H x W x 3)")
    K = frame.intrinsics or CameraIntrinsics.estimate(frame.points)
    if K is None:
        raise InputError("target detection needs camera intrinsics (none stored, none recoverable)")
    P = frame.points.astype(np.float64)
    H, W = P.shape[:2]
    valid = np.isfinite(P).all(axis=2) & (P[..., 2] > 0)
    if int(valid.sum()) < MIN_BLOB_PIXELS:
        return TargetDetection(False, f"only {int(valid.sum())} valid points in the frame")
    flat_points = P.reshape(-1, 3)

    best = None
    for pix in _candidates(P, valid, params, device):
        X = flat_points[pix]
        z_med = float(np.median(X[:, 2]))
        if pix.size > 3.0 * target.area * K.fx * K.fy / z_med ** 2:
            continue                    # more pixels than a face-on plate at this range: background
        fit = _plate_plane(X, params, device)
        if fit is None:
            continue
        n, d, inl, rms = fit
        completeness = float(_footprints(X[inl], d, K).sum()) / target.area
        # The plate: the planar blob whose area is nearest the hexagon's.
        score = abs(math.log(max(completeness, 1e-6)))
        if best is None or score < best[0]:
            best = (score, n, d, pix[inl], rms, completeness)
    if best is None:
        return TargetDetection(False, "no plate-sized planar blob in the frame")
    _, n, d, pix, rms, completeness = best
    if not (0.3 <= completeness <= 2.0):
        return TargetDetection(False, f"no plate-sized planar blob (the nearest has {completeness:.2f} of the "
                                      "hexagon's area)")

    mask = np.zeros(H * W, dtype=bool)
    mask[pix] = True
    mask = mask.reshape(H, W)
    rays = _pixel_rays(K)                                      # (x/z, y/z, 1) of every pixel
    n, d, rms = _interior_plane(P, mask, n, d, rms)
    mask = _silhouette(P, mask, rays, n, d, max(rms, 5e-4), params)
    on_plane = rays[mask] * (d / (rays[mask] @ n))[:, None]   # ray-plane intersections
    w = _footprints(on_plane, d, K)
    silhouette_centre = (w[:, None] * on_plane).sum(axis=0) / w.sum()
    shift = _side_shift(silhouette_centre, n, d, target.thickness)
    centroid = silhouette_centre - 0.5 * shift
    completeness = float(w.sum()) / (target.area + np.linalg.norm(shift) * 1.86 * target.circumradius)
    X = flat_points[pix]
    view = -centroid / np.linalg.norm(centroid)
    tilt = math.degrees(math.acos(min(1.0, abs(float(n @ view)))))
    occluded = _occluded_outline(P, mask, n, d, params.occluder_gap)
    rows, cols = np.nonzero(mask)
    m = params.border_margin
    at_border = bool(rows.min() < m or cols.min() < m or rows.max() >= H - m or cols.max() >= W - m)
    quality = {"n_points": int(mask.sum()), "inlier_rms_mm": rms * 1e3, "completeness": completeness,
               "occluded_outline": occluded, "range_m": float(np.linalg.norm(centroid)),
               "tilt_deg": tilt, "mean_offset_mm": float(np.linalg.norm(X.mean(axis=0) - centroid) * 1e3)}

    def refuse(reason: str) -> TargetDetection:
        return TargetDetection(False, reason, centroid, n, quality, mask)

    if mask.sum() < params.min_points:
        return refuse(f"too few plate points ({int(mask.sum())} < {params.min_points})")
    if at_border:
        return refuse("plate cut by the image border")
    if occluded > params.max_occluded:
        return refuse(f"plate occluded ({occluded:.0%} of its outline borders something nearer)")
    if completeness < params.min_completeness:
        return refuse(f"plate partly seen ({completeness:.0%} of the hexagon's area)")
    if completeness > params.max_completeness:
        return refuse(f"plate blob too large ({completeness:.0%} of the hexagon's area): not the plate alone")
    if tilt > params.max_tilt_deg:
        return refuse(f"plate seen too obliquely ({tilt:.0f} deg > {params.max_tilt_deg:.0f} deg)")
    return TargetDetection(True, None, centroid, n, quality, mask)


_RAYS: dict[CameraIntrinsics, np.ndarray] = {}


def _pixel_rays(K: CameraIntrinsics) -> np.ndarray:
    """(H, W, 3) rays ``((u - cx)/fx, (v - cy)/fy, 1)`` through every pixel centre."""
    rays = _RAYS.get(K)
    if rays is None:
        u = (np.arange(K.width) - K.cx) / K.fx
        v = (np.arange(K.height) - K.cy) / K.fy
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((K.height, K.width))), axis=-1)
        if len(_RAYS) > 4:
            _RAYS.clear()
        _RAYS[K] = rays
    return rays


def _erode(mask: np.ndarray) -> np.ndarray:
    # not cloud.pixels.erode: here the image border counts as inside the plate
    return ~dilate(~mask, 1)


def _interior_plane(P: np.ndarray, mask: np.ndarray, n: np.ndarray, d: float, rms: float):
    """Least-squares plane of the pixels 2 px inside the outline (no side faces, no mixed pixels)."""
    inner = _erode(_erode(mask))
    X = P[inner]
    if len(X) < 50:
        return n, d, rms
    c = X.mean(axis=0)
    _, _, vt = np.linalg.svd(X - c, full_matrices=False)
    n2 = vt[2] if vt[2] @ n > 0 else -vt[2]
    d2 = float(n2 @ c)
    return n2, d2, math.sqrt(float(np.mean((X @ n2 - d2) ** 2)))


def _silhouette(P: np.ndarray, mask: np.ndarray, rays: np.ndarray, n: np.ndarray, d: float, sigma: float,
                params: DetectionParams) -> np.ndarray:
    """The pixels whose rays hit the plate (face or the side faces seen at a tilt).

    Depth sensors return *mixed* depths where a pixel's footprint straddles an
    edge (flying pixels), and at a tilt the camera sees a band of the plate's
    side faces up to ``thickness`` behind the face. The plane's inlier test
    drops such pixels unevenly around the outline (more where the background is
    far), which drags the centroid. Growing from the inliers (3 rings at most),
    a pixel with background ``z_b`` behind it (the farthest depth within 2 px)
    is plate when ``-3 sigma < z - z_face < (z_b - z_face) / 2``:
    a mixed depth is the footprint-weighted mix of both surfaces, so "nearer the
    plate than the background" is "more than half on the plate", the rule an
    ideal pixel follows. Dropouts enclosed by the plate are plate.
    """
    H, W = mask.shape
    z = P[..., 2]
    mask = mask.copy()
    dr, dc = np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij")
    for _ in range(3):
        ring_r, ring_c = np.nonzero(dilate(mask, 1) & ~mask)
        if not ring_r.size:
            break
        z_ring = z[ring_r, ring_c]
        z_face = d / (rays[ring_r, ring_c] @ n)
        zn = z[np.clip(ring_r[:, None] + dr.reshape(1, -1), 0, H - 1),
               np.clip(ring_c[:, None] + dc.reshape(1, -1), 0, W - 1)]
        gap = np.where(np.isfinite(zn), zn, -np.inf).max(axis=1) - z_face
        above = z_ring - z_face
        take = (np.isfinite(z_ring) & (gap > 2.0 * params.distance_threshold) & (above > -3.0 * sigma)
                & (above < 0.5 * gap))
        if not take.any():
            break
        mask[ring_r[take], ring_c[take]] = True
    hole = ~mask & ~np.isfinite(z)
    hole[1:-1, 1:-1] &= mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    hole[[0, -1], :] = False
    hole[:, [0, -1]] = False
    return mask | hole


def _side_shift(centre: np.ndarray, n: np.ndarray, d: float, thickness: float) -> np.ndarray:
    """In-plane offset ``s`` of the back face's image on the face plane.

    The back face is the face moved ``thickness`` away from the camera; seen
    through the face plane it is the face shifted by ``s`` (and scaled by
    ``|d|/(|d|+t)``, negligibly). The silhouette, the hull of both, is centrally
    symmetric about ``c + s/2``: its centroid is the face centre plus ``s/2``.
    """
    if thickness <= 0:
        return np.zeros(3)
    k = abs(d) / (abs(d) + thickness)
    return k * (centre - thickness * n) - centre


def _footprints(points: np.ndarray, d: float, K: CameraIntrinsics) -> np.ndarray:
    """Area (m^2) each pixel covers on the plane ``n.x = d`` at ``points`` (N,3): z^3/(fx fy |d|)."""
    z = points[:, 2]
    return z ** 3 / (K.fx * K.fy * abs(d))


def _plate_plane(pts: np.ndarray, params: DetectionParams, device: str | None):
    """RANSAC plane, then least-squares refits. Returns ``(n, d, inliers, rms)`` or None.

    The plane is ``n.x = d`` with ``n`` facing the camera, so ``d < 0`` and a
    pixel ray ``(x/z, y/z, 1)`` meets it at depth ``z = d / (ray.n)``.
    """
    model = _ransac_plane(pts, params, device)
    if model is None:
        return None
    n, d = model
    inl = np.abs(pts @ n - d) < params.distance_threshold
    for _ in range(3):  # refit on the inliers; inliers re-chosen at refit_sigmas x RMS
        if inl.sum() < 3:
            return None
        c = pts[inl].mean(axis=0)
        _, _, vt = np.linalg.svd(pts[inl] - c, full_matrices=False)
        n = vt[2]
        d = float(n @ c)
        dist = pts @ n - d
        rms = math.sqrt(float(np.mean(dist[inl] ** 2)))
        inl = np.abs(dist) < min(params.distance_threshold, max(params.refit_sigmas * rms, 1e-4))
    if inl.sum() < 3:
        return None
    rms = math.sqrt(float(np.mean((pts[inl] @ n - d) ** 2)))
    if d > 0:
        n, d = -n, -d
    return n, d, inl, rms


def _ransac_plane(pts: np.ndarray, params: DetectionParams, device: str | None):
    """RANSAC plane of ``pts`` (kernels' ``fit_plane``) as ``(unit normal, d)`` with ``n.x = d``."""
    from weldseam.kernels.ransac import RansacParams, fit_plane

    res = fit_plane(pts.astype(np.float32), RansacParams(distance_threshold=params.distance_threshold,
                                                         max_iterations=params.ransac_iterations,
                                                         seed=params.seed), device=device)
    if not res.found:
        return None
    a, b, c, e = (float(v) for v in np.asarray(res.model).reshape(4))
    norm = math.sqrt(a * a + b * b + c * c)
    return np.array([a, b, c]) / norm, -e / norm


def _candidates(P: np.ndarray, valid: np.ndarray, params: DetectionParams, device: str | None) -> list[np.ndarray]:
    """Flat pixel indices of depth-continuous blobs, largest first (at most 12).

    Organized connected components (PCL's ``OrganizedConnectedComponentSegmentation``)
    join neighbouring pixels closer than ``join_distance + join_depth_factor z``:
    exact full-resolution membership in time linear in the pixels.
    """
    from weldseam.kernels.organized_components import OrganizedComponentParams, organized_components

    res = organized_components(P.astype(np.float32), mask=valid, device=device, params=OrganizedComponentParams(
        distance_threshold=params.join_distance, depth_factor=params.join_depth_factor,
        connectivity=8, min_size=MIN_BLOB_PIXELS))
    labels = np.asarray(res.labels).reshape(-1)
    order = np.argsort(labels, kind="stable")
    cuts = np.flatnonzero(np.diff(labels[order])) + 1
    groups = [g for g in np.split(order, cuts) if g.size and labels[g[0]] >= 0]
    groups.sort(key=len, reverse=True)
    return groups[:12]


def _occluded_outline(P: np.ndarray, mask: np.ndarray, n: np.ndarray, d: float, gap: float) -> float:
    """Share of the pixels just outside the plate that see something nearer than the plate's plane."""
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    grown[:-1] |= mask[1:]
    grown[:, 1:] |= mask[:, :-1]
    grown[:, :-1] |= mask[:, 1:]
    ring = grown & ~mask
    if not ring.any():
        return 0.0
    X = P[ring]
    seen = np.isfinite(X).all(axis=1)
    X = X[seen]
    rays = X / X[:, 2:3]
    z_plane = d / (rays @ n)                      # depth of the plate's plane along each ring ray
    nearer = X[:, 2] < z_plane - gap
    return float(nearer.sum()) / float(ring.sum())
