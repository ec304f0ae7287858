"""NumPy reference of :mod:`weldseam.kernels.ransac` (the tests' oracle).

Hypotheses, subsample and scoring follow exactly the schedule described in
:mod:`weldseam.kernels.ransac`, so kernel and reference draw the same samples;
this module implements that specification on its own (constants, hash, models,
refinement), sharing no code with the kernel module it checks.
"""

from __future__ import annotations

import math

import numpy as np

M32 = np.uint64(0xFFFFFFFF)
SAMPLE_SIZE = {"plane": 3, "sphere": 4, "cylinder": 2}
BATCHES = (32, 64, 128)  # hypotheses per round: 32, then 64, then 128 per round
SCORE_POINTS = 2048      # candidates (evenly strided) that score the hypotheses


def batch_size(round_index: int) -> int:
    return BATCHES[min(round_index, len(BATCHES) - 1)]


def pcg_hash(v: np.ndarray) -> np.ndarray:
    """PCG-RXS-M-XS 32-bit hash (Jarzynski & Olano 2020), vectorised over uint32 values."""
    v = np.asarray(v, np.uint64) & M32
    state = (v * np.uint64(747796405) + np.uint64(2891336453)) & M32
    word = (((state >> ((state >> np.uint64(28)) + np.uint64(4))) ^ state) * np.uint64(277803737)) & M32
    return ((word >> np.uint64(22)) ^ word) & M32


def sample_indices(seed: int, first: int, count: int, s: int, m: int) -> np.ndarray:
    """(count, s) candidate positions of hypotheses ``first .. first+count-1``."""
    base = pcg_hash(np.uint64(seed & 0xFFFFFFFF))
    i = np.arange(first, first + count, dtype=np.uint64)[:, None]
    k = np.arange(s, dtype=np.uint64)[None, :]
    h = pcg_hash((i * np.uint64(8) + k + base) & M32)
    return (h % np.uint64(m)).astype(np.int64)


def score_subset(m: int) -> np.ndarray:
    s = min(m, SCORE_POINTS)
    return (np.arange(s, dtype=np.int64) * m) // s


# ---------------------------------------------------------------- models (float32 like the kernel)

def plane_from_samples(p: np.ndarray):
    """(H, 3, 3) -> coefficients (H, 4), valid (H,)."""
    a = p[:, 1] - p[:, 0]
    b = p[:, 2] - p[:, 0]
    n = np.cross(a, b)
    ln = np.linalg.norm(n, axis=1)
    valid = ln > 1e-12
    n = n / np.where(valid, ln, 1)[:, None]
    d = -(n * p[:, 0]).sum(axis=1)
    return np.concatenate([n, d[:, None]], axis=1), valid


def sphere_from_samples(p: np.ndarray):
    """(H, 4, 3) -> (cx, cy, cz, r) (H, 4), valid (H,): circumsphere of 4 points."""
    a = 2.0 * (p[:, 1:] - p[:, :1])                      # (H, 3, 3)
    rhs = (p[:, 1:] ** 2).sum(axis=2) - (p[:, :1] ** 2).sum(axis=2)
    det = np.linalg.det(a)
    valid = np.abs(det) > 1e-12
    a[~valid] = np.eye(3)
    c = np.linalg.solve(a, rhs[..., None])[..., 0]
    r = np.linalg.norm(p[:, 0] - c, axis=1)
    return np.concatenate([c, r[:, None]], axis=1), valid & np.isfinite(r)


def cylinder_from_samples(p: np.ndarray, n: np.ndarray):
    """(H, 2, 3) points and normals -> (point, axis, r) (H, 7), valid (H,) (PCL's construction)."""
    p1, p2, n1, n2 = p[:, 0], p[:, 1], n[:, 0], n[:, 1]
    w = n1 + p1 - p2
    a = (n1 * n1).sum(1)
    b = (n1 * n2).sum(1)
    c = (n2 * n2).sum(1)
    d = (n1 * w).sum(1)
    e = (n2 * w).sum(1)
    den = a * c - b * b
    par = den < 1e-8
    with np.errstate(invalid="ignore", divide="ignore"):
        sc = np.where(par, 0.0, (b * e - c * d) / np.where(par, 1, den))
        tc = np.where(par, np.where(b > c, d / np.where(b == 0, 1, b), e / np.where(c == 0, 1, c)),
                      (a * e - b * d) / np.where(par, 1, den))
    line_pt = p1 + n1 + sc[:, None] * n1
    line_dir = p2 + tc[:, None] * n2 - line_pt
    ln = np.linalg.norm(line_dir, axis=1)
    valid = (ln > 1e-12) & ~par
    line_dir = line_dir / np.where(ln > 0, ln, 1)[:, None]
    r = np.linalg.norm(np.cross(p1 - line_pt, line_dir), axis=1)
    return np.concatenate([line_pt, line_dir, r[:, None]], axis=1), valid & np.isfinite(r)


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Acute angle between lines along u and v (rows), radians."""
    nu = np.linalg.norm(u, axis=-1)
    nv = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.abs((u * v).sum(-1)) / (nu * nv)
    return np.arccos(np.clip(np.nan_to_num(c, nan=1.0), 0.0, 1.0))


def distances(kind: str, model: np.ndarray, p: np.ndarray, n: np.ndarray | None, weight: float) -> np.ndarray:
    """Distance of points ``p`` (P, 3) to each model (H, k) -> (H, P) (PCL's SACMODEL_* distances).

    With normals ``n`` the distance blends in the angle between each normal and the
    model's normal direction at the point (the plane's normal, the sphere's radius,
    the cylinder's perpendicular): PCL's normal_distance_weight."""
    model = np.atleast_2d(model)
    if kind == "plane":
        d = np.abs(p @ model[:, :3].T + model[:, 3]).T
        direction = model[:, None, :3]
    elif kind == "sphere":
        direction = p[None, :, :] - model[:, None, :3]
        d = np.abs(np.linalg.norm(direction, axis=2) - model[:, 3:4])
    else:  # cylinder
        v = p[None, :, :] - model[:, None, :3]
        ax = model[:, None, 3:6]
        along = (v * ax).sum(axis=2, keepdims=True)
        direction = v - along * ax
        d = np.abs(np.linalg.norm(direction, axis=2) - model[:, 6:7])
    if n is not None:
        ang = _angle(n[None, :, :], direction)
        d = np.abs(weight * ang + (1 - weight) * d)
    return d


def check_model(kind, model, valid, radius_min, radius_max, axis, eps_angle):
    ok = valid.copy()
    if kind in ("sphere", "cylinder"):
        r = model[:, -1]
        ok &= (r >= radius_min) & (r <= radius_max)
    if axis is not None and kind in ("plane", "cylinder"):
        direction = model[:, :3] if kind == "plane" else model[:, 3:6]
        ok &= _angle(direction, np.asarray(axis, np.float64)[None, :]) <= eps_angle
    return ok


def models_from_samples(kind, p, n):
    if kind == "plane":
        return plane_from_samples(p)
    if kind == "sphere":
        return sphere_from_samples(p)
    return cylinder_from_samples(p, n)


# ---------------------------------------------------------------- refinement (float64)

def refine(kind: str, model: np.ndarray, p: np.ndarray, n: np.ndarray | None) -> np.ndarray:
    """Least-squares refit of ``model`` to its inliers ``p`` (float64).

    Plane: PCA. Sphere and cylinder: scipy's Levenberg-Marquardt (MINPACK) on the
    geometric residuals, an optimiser independent of the kernel module's Gauss-Newton;
    both reach the same least-squares minimum. The cylinder is parametrised about the
    initial model (axis tilt and axis-point shift along two normals of the axis, radius),
    which leaves no free direction for the optimiser.
    """
    from scipy.optimize import least_squares

    p = p.astype(np.float64)
    if kind == "plane":
        if len(p) < 3:
            return model
        c = p.mean(axis=0)
        q = p - c
        evals, evecs = np.linalg.eigh(q.T @ q)
        nrm = evecs[:, 0]
        if nrm @ model[:3] < 0:
            nrm = -nrm
        return np.array([*nrm, -nrm @ c])
    tight = dict(method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    if kind == "sphere":
        if len(p) < 4:
            return model
        fit = least_squares(lambda x: np.linalg.norm(p - x[:3], axis=1) - x[3], np.asarray(model, np.float64), **tight)
        return np.array([*fit.x[:3], abs(fit.x[3])])
    if len(p) < 5:
        return model
    ax0 = model[3:6] / np.linalg.norm(model[3:6])
    u = np.cross(ax0, [1.0, 0, 0] if abs(ax0[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(ax0, u)

    def unpack(x):
        ax = ax0 + x[0] * u + x[1] * w
        return model[:3] + x[2] * u + x[3] * w, ax / np.linalg.norm(ax), x[4]

    def residuals(x):
        pt, ax, r = unpack(x)
        v = p - pt
        return np.linalg.norm(v - np.outer(v @ ax, ax), axis=1) - r

    fit = least_squares(residuals, np.array([0.0, 0.0, 0.0, 0.0, float(model[6])]), **tight)
    pt, ax, r = unpack(fit.x)
    return np.array([*pt, *ax, abs(r)])


def ransac_reference(kind: str, points: np.ndarray, normals: np.ndarray | None, mask: np.ndarray | None,
                     distance_threshold: float, max_iterations: int, seed: int, probability: float,
                     normal_distance_weight: float, radius_min: float, radius_max: float,
                     axis, eps_angle: float, refine_model: bool = True):
    """Return ``(model, inliers (N,) bool, iterations)``; model is NaN when none was found."""
    p = np.asarray(points, np.float32).reshape(-1, 3)
    nrm = None if normals is None else np.asarray(normals, np.float32).reshape(-1, 3)
    ok = np.isfinite(p).all(axis=1)
    if nrm is not None:
        ok &= np.isfinite(nrm).all(axis=1)
    if mask is not None:
        ok &= np.asarray(mask, bool).reshape(-1)
    cand = np.nonzero(ok)[0]
    m = len(cand)
    s = SAMPLE_SIZE[kind]
    k = 7 if kind == "cylinder" else 4
    none = (np.full(k, np.nan), np.zeros(len(p), bool), 0)
    if m < s:
        return none
    sub = cand[score_subset(m)]
    ps, ns = p[sub].astype(np.float64), None if nrm is None else nrm[sub].astype(np.float64)
    thr = distance_threshold
    best_score, best_model, done, rnd = -1, None, 0, 0
    needed = max_iterations
    while done < min(needed, max_iterations):
        count = min(batch_size(rnd), max_iterations - done)
        rnd += 1
        pos = sample_indices(seed, done, count, s, m)
        idx = cand[pos]
        models, valid = models_from_samples(kind, p[idx].astype(np.float64),
                                            None if nrm is None else nrm[idx].astype(np.float64))
        valid &= check_model(kind, models, valid, radius_min, radius_max, axis, eps_angle)
        scores = (distances(kind, models, ps, ns, normal_distance_weight) < thr).sum(axis=1)
        scores = np.where(valid, scores, -1)
        j = int(np.argmax(scores))
        if scores[j] > best_score:
            best_score, best_model = int(scores[j]), models[j]
        done += count
        if best_score > 0:
            w = best_score / len(sub)
            denom = math.log(max(1e-300, 1.0 - w ** s)) if w < 1 else -math.inf
            needed = 0 if denom == -math.inf else int(math.ceil(math.log(1.0 - probability) / denom))
    if best_model is None:
        return none[0], none[1], done
    all_d = distances(kind, best_model, p[cand].astype(np.float64),
                      None if nrm is None else nrm[cand].astype(np.float64), normal_distance_weight)[0]
    inl = cand[all_d < thr]
    model = best_model
    if refine_model and len(inl):
        model = refine(kind, best_model, p[inl], None)
        all_d = distances(kind, model, p[cand].astype(np.float64),
                          None if nrm is None else nrm[cand].astype(np.float64), normal_distance_weight)[0]
        inl = cand[all_d < thr]
    if kind == "plane" and model[3] < 0:
        model = -model
    inliers = np.zeros(len(p), bool)
    inliers[inl] = True
    return model, inliers, done
