"""Beyond the paper, step 9: a seam with no gap to see (tight gaps, touching parts).

When no two objects face each other across a gap, the halves lie in one
object. Their joint still leaves marks on the surface, inside the object's
outline (its own silhouette does not count):

- concave creases: high-curvature edges across which the normals converge, where
  touching parts meet (fillet and lap joints);
- depth jumps inside the object: one half's rim stepping down to the other.

The seam is the longest curve these marks form: the same principal-curve fit
as the weld path, required to be long and densely marked along its length.
Seam points are the object's points within a small margin of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weldseam.cloud.pixels import erode
from weldseam.kernels import nearest_neighbor, radius_count
from weldseam.seam._path import fit_path

MIN_MARKED = 0.6     # fraction of the curve's length with marks within 3 px
MIN_MARKS_PER_PIXEL = 0.8
MIN_BALANCE = 0.2    # the smaller side of the object holds at least this fraction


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


def _two_surfaces(obj: np.ndarray, normals: np.ndarray, path: np.ndarray, footprint: float,
                  device: str | None) -> tuple[float, float]:
    """The surfaces either side of the line: angle (deg) between their mean normals, and the
    step between them (m): side B's median distance to side A's least-squares plane.

    Sides are the object's points ``2-8 px`` from the line (the crease itself left out), split by
    the sign of ``(p - P_k) . (t_k x n_p)``. A crease between two parts bends (fillet, T) or
    steps (lap); a line drawn across one smooth surface does neither."""
    d, k = nearest_neighbor(obj, path, 8.0 * footprint, device=device)
    ok = np.isfinite(d) & (d >= 2.0 * footprint) & np.isfinite(normals).all(1)
    if ok.sum() < 20:
        return 0.0, 0.0
    p, n, kk = obj[ok], normals[ok], k[ok]
    t = np.gradient(path, axis=0)[kk]
    side = ((p - path[kk]) * np.cross(t, n)).sum(1) > 0
    if side.sum() < 10 or (~side).sum() < 10:
        return 0.0, 0.0
    na, nb = n[side].mean(0), n[~side].mean(0)
    cos = float(na @ nb / max(np.linalg.norm(na) * np.linalg.norm(nb), 1e-12))
    pa = p[side]
    c = pa.mean(0)
    _, vecs = np.linalg.eigh((pa - c).T @ (pa - c))
    step = float(np.abs(np.median((p[~side] - c) @ vecs[:, 0])))
    return float(np.degrees(np.arccos(np.clip(abs(cos), -1.0, 1.0)))), step


@dataclass
class ContactLine:
    path: np.ndarray        # (K, 3) principal curve through the marks
    marks: np.ndarray       # (m, 3) the marks' points
    kind: str               # "touching" (mostly creases) or "tight" (steps)
    pixels: np.ndarray      # flat indices of the object holding it
    terms: dict | None = None  # evidence: marked, marks_per_pixel, balance, crease_fraction, residual_px


def find_contact(points: np.ndarray, objects: list[np.ndarray], jumps: np.ndarray, concave: np.ndarray,
                 normals: np.ndarray, noise_k: float, focal: float, params, device: str | None
                 ) -> ContactLine | None:
    shape = jumps.shape
    flat = points.reshape(-1, 3)
    best = None
    # The workpiece is the largest thing on the table (the camera is set up to see it;
    # clutter is tools, fixtures, offcuts): only the object of largest extent is tried,
    # because a crease or a step on a smaller one is no reason to weld there.
    extents = [float(np.linalg.norm(np.ptp(flat[o], axis=0))) for o in objects[:6]]
    if not extents:
        return None
    objects = [objects[int(np.argmax(extents))]]
    for obj in objects:
        mask = np.zeros(jumps.size, dtype=bool)
        mask[obj] = True
        mask = mask.reshape(shape)
        inner = erode(mask, 2)
        crease = concave & inner
        marks_mask = crease | (jumps & inner)
        idx = np.flatnonzero(marks_mask.reshape(-1))
        if len(idx) < 10:
            continue
        marks = flat[idx].astype(np.float64)
        # Marks on a line have neighbours along it; scattered noise does not.
        z = float(np.median(marks[:, 2]))
        dense = radius_count(marks, marks, 3.0 * z / focal, device=device) >= 4
        marks, idx = marks[dense], idx[dense]
        if len(idx) < 10:
            continue
        path, _ = fit_path(marks, params, device)
        if len(path) < 2:
            continue
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        d, _ = nearest_neighbor(path, marks, 3.0 * z / focal, device=device)
        marked = float(np.isfinite(d).mean())
        if length < params.interface.min_seam_length or marked < MIN_MARKED:
            continue
        # A line of marks has about one per pixel of its length; a few clumps do not.
        extent = float(np.linalg.norm(path[-1] - path[0]))
        if extent < params.interface.min_seam_length or len(marks) < MIN_MARKS_PER_PIXEL * extent / (z / focal):
            continue
        # A joint divides its object in two; a line along an object's own edge does not.
        balance = _balance(flat[obj].astype(np.float64), path, normals.reshape(-1, 3)[obj], device)
        if balance < MIN_BALANCE:
            continue
        score = length * marked
        if best is None or score > best[0]:
            crease_fraction = float(crease.reshape(-1)[idx].mean())
            kind = "touching" if crease_fraction > 0.5 else "tight"
            dm, _ = nearest_neighbor(marks, path, 6.0 * z / focal, device=device)
            near = np.isfinite(dm)
            residual_px = float(np.sqrt(np.mean(dm[near] ** 2)) / (z / focal)) if near.any() else np.inf
            angle, step = _two_surfaces(flat[obj].astype(np.float64), normals.reshape(-1, 3)[obj], path,
                                        z / focal, device)
            terms = {"side_angle": angle, "step_px": step / (z / focal), "marked": marked, "marks_per_pixel": len(marks) * (z / focal) / extent, "balance": balance,
                     "crease_fraction": crease_fraction, "near_fraction": float(near.mean()),
                     "residual_px": residual_px, "length_px": length / (z / focal)}
            best = (score, ContactLine(path=path, marks=marks, kind=kind, pixels=obj, terms=terms))
    return None if best is None else best[1]
