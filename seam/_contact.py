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


@dataclass
class ContactLine:
    path: np.ndarray        # (K, 3) principal curve through the marks
    marks: np.ndarray       # (m, 3) the marks' points
    kind: str               # "touching" (mostly creases) or "tight" (steps)
    pixels: np.ndarray      # flat indices of the object holding it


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
            kind = "touching" if crease.sum() > 0.5 * len(idx) else "tight"
            best = (score, ContactLine(path=path, marks=marks, kind=kind, pixels=obj))
    return None if best is None else best[1]
