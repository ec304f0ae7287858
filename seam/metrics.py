"""Scores of a seam result against simulator ground truth (the paper's Table I, and more).

Definitions (also in the README):

- tolerance of a ground-truth centre-line sample at depth ``z``:
  ``tol = gap/2 + max(3 mm, 1.5 * z / f)`` (``z / f`` is the pixel footprint;
  for a merged scan in a world frame, where ``z`` is no depth, the sensor's
  footprint at its working height is given instead);
- a predicted seam point is a true positive (TP) when it lies within the
  tolerance of its nearest ground-truth centre-line sample, else a false
  positive (FP);
- a visible ground-truth sample is found when some predicted point lies within
  its tolerance; a visible sample that is not found is a false negative (FN);
- precision = TP / (TP + FP), recall = found / visible, F1 their harmonic mean;
- path error: distance of each 1 mm path sample to the ground-truth centre-line
  polyline; RMS and max in mm. Coverage: fraction of visible samples within
  tolerance of the path;
- torch error: the angle (degrees) between a path sample's torch direction and the
  ground truth's (out of the material) at the nearest centre-line sample, median over
  the path (:func:`torch_error_deg`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

MIN_TOL = 0.003  # m
FOOTPRINT_FACTOR = 1.5


@dataclass(frozen=True)
class SeamScore:
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f1: float
    path_rms_mm: float
    path_max_mm: float
    coverage: float
    n_visible: int

    def to_dict(self) -> dict:
        return asdict(self)


def sample_tolerance(samples: np.ndarray, gap: float, focal: float, footprint: float | None = None) -> np.ndarray:
    if footprint is not None:
        return np.full(len(samples), gap / 2.0 + max(MIN_TOL, FOOTPRINT_FACTOR * footprint))
    z = np.abs(samples[:, 2])
    return gap / 2.0 + np.maximum(MIN_TOL, FOOTPRINT_FACTOR * z / focal)


def _nearest(queries: np.ndarray, targets: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force nearest target for each query (targets are ground-truth samples: few)."""
    dist = np.empty(len(queries))
    idx = np.empty(len(queries), dtype=np.int64)
    t2 = (targets ** 2).sum(1)
    for s in range(0, len(queries), chunk):
        q = queries[s:s + chunk]
        d2 = (q ** 2).sum(1)[:, None] - 2.0 * q @ targets.T + t2[None, :]
        i = np.argmin(d2, axis=1)
        idx[s:s + chunk] = i
        dist[s:s + chunk] = np.sqrt(np.maximum(d2[np.arange(len(q)), i], 0.0))
    return dist, idx


def polyline_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each point to a polyline (point-to-segment, exact)."""
    if len(polyline) == 1:
        return np.linalg.norm(points - polyline[0], axis=1)
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-18)
    out = np.empty(len(points))
    for s in range(0, len(points), 2048):
        p = points[s:s + 2048, None, :]
        t = np.clip(((p - a[None]) * ab[None]).sum(-1) / L2[None], 0.0, 1.0)
        proj = a[None] + t[..., None] * ab[None]
        out[s:s + 2048] = np.sqrt(((p - proj) ** 2).sum(-1).min(axis=1))
    return out


def torch_error_deg(path: np.ndarray, torch_dir: np.ndarray, truth) -> float | None:
    """Median angle (degrees) between the torch directions ``torch_dir (K, 3)`` of ``path (K, 3)``
    and the ground truth's at each sample's nearest centre-line sample; None without both."""
    path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    tdir = np.asarray(torch_dir if torch_dir is not None else np.zeros((0, 3)), dtype=np.float64).reshape(-1, 3)
    seams = [s for s in truth.seams if len(s.centerline)]
    if not len(path) or len(tdir) != len(path) or not seams:
        return None
    centre = np.concatenate([np.asarray(s.centerline, dtype=np.float64).reshape(-1, 3) for s in seams])
    normal = np.concatenate([np.asarray(s.torch_dir, dtype=np.float64).reshape(-1, 3) for s in seams])
    _, i = _nearest(path, centre)
    unit = tdir / np.maximum(np.linalg.norm(tdir, axis=1, keepdims=True), 1e-12)
    cos = np.clip((unit * normal[i]).sum(1) / np.maximum(np.linalg.norm(normal[i], axis=1), 1e-12), -1.0, 1.0)
    return float(np.degrees(np.median(np.arccos(cos))))


def score_seam(seam_points: np.ndarray, path: np.ndarray, truth, focal: float,
               footprint: float | None = None) -> SeamScore:
    """Score predicted ``seam_points (P,3)`` and ``path (K,3)`` against ``truth``.

    ``truth`` is a :class:`weldseam.sim.GroundTruth` (all seams count); ``focal``
    is the camera's focal length in pixels (mean of fx, fy). ``footprint`` (m),
    when given, replaces ``z / focal`` (clouds in a world frame: merged scans).
    """
    samples, tols, visible = [], [], []
    for s in truth.seams:
        c = np.asarray(s.centerline, dtype=np.float64).reshape(-1, 3)
        samples.append(c)
        tols.append(sample_tolerance(c, float(s.gap_m), focal, footprint))
        visible.append(np.asarray(s.visible, dtype=bool).reshape(-1))
    samples_all = np.concatenate(samples) if samples else np.zeros((0, 3))
    tol_all = np.concatenate(tols) if tols else np.zeros(0)
    vis_all = np.concatenate(visible) if visible else np.zeros(0, dtype=bool)
    pred = np.asarray(seam_points, dtype=np.float64).reshape(-1, 3)
    n_vis = int(vis_all.sum())
    if len(pred) and len(samples_all):
        d, i = _nearest(pred, samples_all)
        tp = int((d <= tol_all[i]).sum())
    else:
        tp = 0
    fp = len(pred) - tp
    if n_vis and len(pred):
        vs = samples_all[vis_all]
        d, _ = _nearest(vs, pred)
        found = d <= tol_all[vis_all]
        n_found = int(found.sum())
    else:
        n_found = 0
    fn = n_vis - n_found
    precision = tp / len(pred) if len(pred) else 0.0
    recall = n_found / n_vis if n_vis else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    if len(path) and len(samples):
        dist = np.min([polyline_distance(path, c) for c in samples if len(c)], axis=0)
        rms = float(np.sqrt(np.mean(dist ** 2)) * 1000.0)
        mx = float(dist.max() * 1000.0)
        if n_vis:
            dv, _ = _nearest(samples_all[vis_all], path)
            coverage = float((dv <= tol_all[vis_all]).mean())
        else:
            coverage = 0.0
    else:
        rms = mx = float("nan")
        coverage = 0.0
    return SeamScore(tp=tp, fp=fp, fn=fn, precision=precision, recall=recall, f1=f1, path_rms_mm=rms,
                     path_max_mm=mx, coverage=coverage, n_visible=n_vis)
