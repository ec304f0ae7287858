"""RANSAC for planes, spheres and cylinders with hypotheses scored in parallel.

Schedule (identical on every device, and in the NumPy reference):

* candidates: finite points (with finite normals where normals are used) inside
  ``mask``; ``m`` of them. A fixed, evenly strided subset of at most 2048
  candidates scores the hypotheses;
* rounds of 32, 64, then 128 hypotheses: hypothesis ``i`` takes the candidates
  ``pcg(8 i + k + pcg(seed)) mod m`` for ``k < s`` (``s`` = 3 plane, 4 sphere,
  2 cylinder; PCG hash), builds its model (one thread each), and all of a round's
  hypotheses are scored at once (threads over hypotheses x point chunks) by
  inlier count, ``distance < distance_threshold``;
* after each round the best subset score gives the inlier ratio ``w`` and the
  number of hypotheses needed, ``log(1 - probability) / log(1 - w^s)``
  (PCL's adaptive stop); never more than ``max_iterations``;
* the best hypothesis (ties: the lowest ``i``) selects its inliers among all
  candidates, is refined by least squares on them (plane: PCA of the inliers;
  sphere and cylinder: Gauss-Newton on the geometric distance) and selects the
  final inliers.

Distances (PCL SACMODEL_*): plane ``|n.p + d|``; sphere ``| |p - c| - r |``;
cylinder ``| dist(p, axis) - r |``. With normals the distance becomes
``w * angle + (1 - w) * euclidean`` with ``w = normal_distance_weight`` and the
angle between the point's normal and the model's normal there
(SACMODEL_NORMAL_PLANE / NORMAL_SPHERE / CYLINDER).

Coefficients follow PCL: plane ``(a, b, c, d)`` with ``ax + by + cz + d = 0``,
unit normal, oriented towards the sensor origin (``d >= 0``); sphere
``(cx, cy, cz, r)``; cylinder ``(px, py, pz, ax, ay, az, r)``: a point on the
axis, the unit axis direction, the radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from weldseam.errors import InputError
from weldseam.kernels._arrays import ChunkedEngine, ThreadEngines, as_points, to_device, to_host
from weldseam.kernels._compact import flagged_positions, inclusive_scan
from weldseam.kernels._funcs import chunk_span, finite3, unmasked
from weldseam.kernels.device import resolve_device, warp

wp = warp()
wp.set_module_options({"enable_backward": False})  # forward-only kernels: half the code to compile

__all__ = ["RansacParams", "RansacResult", "fit_plane", "fit_sphere", "fit_cylinder"]


@dataclass(frozen=True)
class RansacParams:
    """Parameters of :func:`fit_plane`, :func:`fit_sphere` and :func:`fit_cylinder` (PCL names).

    distance_threshold: inlier distance in metres (PCL ``setDistanceThreshold``), default 0.005.
    max_iterations: most hypotheses (PCL ``setMaxIterations``), default 1000.
    seed: random seed; the same seed gives the same model, default 0.
    probability: confidence of the adaptive stop (PCL ``setProbability``), default 0.99.
    normal_distance_weight: weight of the normal angle (radians) against the distance
        (metres) where normals are given (PCL ``setNormalDistanceWeight``), default 0.1.
    radius_min, radius_max: accepted sphere/cylinder radius in metres (PCL ``setRadiusLimits``),
        default 0 and unlimited.
    axis: optional unit vector; planes must have their normal, cylinders their axis,
        within ``eps_angle`` of it (PCL SACMODEL_PERPENDICULAR_PLANE ``setAxis``), default None.
    eps_angle: angle tolerance in radians for ``axis`` (PCL ``setEpsAngle``), default 0.
    optimize_coefficients: refine the best model on its inliers (PCL
        ``setOptimizeCoefficients``), default True.
    """

    distance_threshold: float = 0.005
    max_iterations: int = 1000
    seed: int = 0
    probability: float = 0.99
    normal_distance_weight: float = 0.1
    radius_min: float = 0.0
    radius_max: float = math.inf
    axis: tuple[float, float, float] | None = None
    eps_angle: float = 0.0
    optimize_coefficients: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.distance_threshold) and self.distance_threshold > 0):
            raise InputError(f"ransac: distance_threshold must be a positive number of metres, "
                             f"got {self.distance_threshold}")
        if int(self.max_iterations) < 1:
            raise InputError(f"ransac: max_iterations must be >= 1, got {self.max_iterations}")
        if not (0 < self.probability < 1):
            raise InputError(f"ransac: probability must be in (0, 1), got {self.probability}")
        if not (0 <= self.normal_distance_weight <= 1):
            raise InputError(f"ransac: normal_distance_weight must be in [0, 1], got {self.normal_distance_weight}")
        if not (0 <= self.radius_min <= self.radius_max):
            raise InputError(f"ransac: need 0 <= radius_min <= radius_max, got {self.radius_min}, {self.radius_max}")
        if self.axis is not None:
            a = np.asarray(self.axis, np.float64)
            if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) == 0:
                raise InputError(f"ransac: axis must be a non-zero 3-vector, got {self.axis}")
            object.__setattr__(self, "axis", tuple(float(x) for x in a / np.linalg.norm(a)))
        if not (0 <= self.eps_angle <= math.pi):
            raise InputError(f"ransac: eps_angle must be in [0, pi] radians, got {self.eps_angle}")


@dataclass(frozen=True)
class RansacResult:
    """model: coefficients (float64, PCL order; NaN when nothing was found);
    inliers (N,) bool; n_inliers; score (the inlier count, PCL's RANSAC score);
    iterations: hypotheses generated."""

    model: np.ndarray
    inliers: np.ndarray
    n_inliers: int
    score: float
    iterations: int

    @property
    def found(self) -> bool:
        return bool(np.isfinite(self.model).all()) and self.n_inliers > 0


# ----------------------------------------------------------------------------- kernels

KIND = {"plane": 0, "sphere": 1, "cylinder": 2}
NCOEF = 7  # model slots per hypothesis (the cylinder's 7; planes and spheres use 4)
SAMPLE_SIZE = {"plane": 3, "sphere": 4, "cylinder": 2}  # points (with normals: cylinder) per hypothesis
BATCHES = (32, 64, 128)  # hypotheses per round: 32, then 64, then 128 every later round
SCORE_POINTS = 2048  # evenly strided candidates that score the hypotheses


_PCG_INC = wp.constant(wp.uint32(2891336453))


@wp.func
def _pcg(v: wp.uint32) -> wp.uint32:
    state = v * wp.uint32(747796405) + _PCG_INC
    word = ((state >> ((state >> wp.uint32(28)) + wp.uint32(4))) ^ state) * wp.uint32(277803737)
    return (word >> wp.uint32(22)) ^ word


@wp.func
def _acute_angle(u: wp.vec3d, v: wp.vec3d) -> wp.float64:
    den = wp.length(u) * wp.length(v)
    if den == wp.float64(0.0):
        return wp.float64(0.0)
    c = wp.abs(wp.dot(u, v)) / den
    return wp.acos(wp.clamp(c, wp.float64(0.0), wp.float64(1.0)))


@wp.func
def _distance(kind: int, m: wp.array(dtype=wp.float64), o: int, p: wp.vec3d, nrm: wp.vec3d, use_normals: int,
              weight: wp.float64) -> wp.float64:
    """PCL's SACMODEL_* distance of point p (normal nrm) to the model at m[o:o+7]."""
    d = wp.float64(0.0)
    dirv = wp.vec3d()
    if kind == 0:
        dirv = wp.vec3d(m[o], m[o + 1], m[o + 2])
        d = wp.abs(wp.dot(p, dirv) + m[o + 3])
    elif kind == 1:
        dirv = p - wp.vec3d(m[o], m[o + 1], m[o + 2])
        d = wp.abs(wp.length(dirv) - m[o + 3])
    else:
        v = p - wp.vec3d(m[o], m[o + 1], m[o + 2])
        ax = wp.vec3d(m[o + 3], m[o + 4], m[o + 5])
        dirv = v - wp.dot(v, ax) * ax
        d = wp.abs(wp.length(dirv) - m[o + 6])
    if use_normals == 1:
        d = wp.abs(weight * _acute_angle(nrm, dirv) + (wp.float64(1.0) - weight) * d)
    return d


@wp.kernel(enable_backward=False)
def _candidate_flags(points: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3), use_normals: int,
                     mask: wp.array(dtype=wp.uint8), use_mask: int, flag: wp.array(dtype=wp.int32), n: int,
                     chunk: int):
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        f = 0
        if finite3(points[i]):
            f = 1
            if use_normals == 1 and not finite3(normals[i]):
                f = 0
            if not unmasked(mask, use_mask, i):
                f = 0
        flag[i] = f
        i += 1


@wp.kernel(enable_backward=False)
def _gather_subset(points: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3), use_normals: int,
                   cand: wp.array(dtype=wp.int32), m: int, sub_p: wp.array(dtype=wp.vec3d),
                   sub_n: wp.array(dtype=wp.vec3d), n: int, chunk: int):
    # The scoring subset: candidates (t * m) / S for t < S, evenly strided.
    i, end = chunk_span(wp.tid(), chunk, n)
    while i < end:
        j = cand[int((wp.int64(i) * wp.int64(m)) / wp.int64(n))]
        sub_p[i] = wp.vec3d(points[j])
        if use_normals == 1:
            sub_n[i] = wp.vec3d(normals[j])
        i += 1


@wp.kernel(enable_backward=False)
def _hypotheses(points: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3), cand: wp.array(dtype=wp.int32),
                m: int, kind: int, seed: wp.uint32, first: int, radius_min: wp.float64,
                radius_max: wp.float64, use_axis: int, axis: wp.vec3d, eps_angle: wp.float64,
                models: wp.array(dtype=wp.float64), valid: wp.array(dtype=wp.int32), n: int, chunk: int):
    # One hypothesis per element: hash-drawn samples -> model coefficients (float64).
    t = wp.tid()
    seed_hash = _pcg(seed)
    h = t * chunk
    end = wp.min(n, h + chunk)
    while h < end:
        i = wp.uint32(first + h)
        s = 3
        if kind == 1:
            s = 4
        if kind == 2:
            s = 2
        p0 = wp.vec3d()
        p1 = wp.vec3d()
        p2 = wp.vec3d()
        p3 = wp.vec3d()
        n0 = wp.vec3d()
        n1 = wp.vec3d()
        for k in range(4):
            if k < s:
                hv = _pcg(i * wp.uint32(8) + wp.uint32(k) + seed_hash)
                j = cand[int(hv % wp.uint32(m))]
                q = wp.vec3d(points[j])
                if k == 0:
                    p0 = q
                    if kind == 2:
                        n0 = wp.vec3d(normals[j])
                if k == 1:
                    p1 = q
                    if kind == 2:
                        n1 = wp.vec3d(normals[j])
                if k == 2:
                    p2 = q
                if k == 3:
                    p3 = q
        o = h * NCOEF
        ok = int(1)
        direction = wp.vec3d()
        if kind == 0:
            pn = wp.cross(p1 - p0, p2 - p0)
            pl = wp.length(pn)
            if pl > wp.float64(1e-12):
                pn = pn / pl
            else:
                ok = 0
            models[o + 0] = pn[0]
            models[o + 1] = pn[1]
            models[o + 2] = pn[2]
            models[o + 3] = -wp.dot(pn, p0)
            direction = pn
        elif kind == 1:
            am = wp.matrix_from_rows(wp.float64(2.0) * (p1 - p0), wp.float64(2.0) * (p2 - p0),
                                     wp.float64(2.0) * (p3 - p0))
            bv = wp.vec3d(wp.dot(p1, p1) - wp.dot(p0, p0), wp.dot(p2, p2) - wp.dot(p0, p0),
                          wp.dot(p3, p3) - wp.dot(p0, p0))
            det = wp.determinant(am)
            centre = wp.vec3d()
            rs = wp.float64(0.0)
            if wp.abs(det) > wp.float64(1e-12):
                centre = wp.inverse(am) * bv
                rs = wp.length(p0 - centre)
                if not (rs >= radius_min and rs <= radius_max):
                    ok = 0
            else:
                ok = 0
            models[o + 0] = centre[0]
            models[o + 1] = centre[1]
            models[o + 2] = centre[2]
            models[o + 3] = rs
        else:
            # PCL's SampleConsensusModelCylinder::computeModelCoefficients
            w = n0 + p0 - p1
            qa = wp.dot(n0, n0)
            qb = wp.dot(n0, n1)
            qc = wp.dot(n1, n1)
            qd = wp.dot(n0, w)
            qe = wp.dot(n1, w)
            den = qa * qc - qb * qb
            sc = wp.float64(0.0)
            tc = wp.float64(0.0)
            if den < wp.float64(1e-8):
                ok = 0
            else:
                sc = (qb * qe - qc * qd) / den
                tc = (qa * qe - qb * qd) / den
            line_pt = p0 + n0 + sc * n0
            line_dir = p1 + tc * n1 - line_pt
            ln = wp.length(line_dir)
            if ln > wp.float64(1e-12):
                line_dir = line_dir / ln
            else:
                ok = 0
            rc = wp.length(wp.cross(p0 - line_pt, line_dir))
            if not (rc >= radius_min and rc <= radius_max):
                ok = 0
            models[o + 0] = line_pt[0]
            models[o + 1] = line_pt[1]
            models[o + 2] = line_pt[2]
            models[o + 3] = line_dir[0]
            models[o + 4] = line_dir[1]
            models[o + 5] = line_dir[2]
            models[o + 6] = rc
            direction = line_dir
        if use_axis == 1 and kind != 1:
            if _acute_angle(direction, axis) > eps_angle:
                ok = 0
        valid[h] = ok
        h += 1


@wp.kernel(enable_backward=False)
def _score(models: wp.array(dtype=wp.float64), valid: wp.array(dtype=wp.int32), kind: int,
           sub_p: wp.array(dtype=wp.vec3d), sub_n: wp.array(dtype=wp.vec3d), n_sub: int, use_normals: int,
           weight: wp.float64, threshold: wp.float64, per_thread: int, scores: wp.array(dtype=wp.int32),
           n: int, chunk: int):
    # Element e = (hypothesis, block of per_thread subset points); scores add up atomically.
    e, end = chunk_span(wp.tid(), chunk, n)
    blocks = (n_sub + per_thread - 1) / per_thread
    while e < end:
        h = e / blocks
        if valid[h] == 1:
            k = (e % blocks) * per_thread
            stop = wp.min(n_sub, k + per_thread)
            cnt = int(0)
            nv = wp.vec3d()
            while k < stop:
                if use_normals == 1:
                    nv = sub_n[k]
                if _distance(kind, models, h * NCOEF, sub_p[k], nv, use_normals, weight) < threshold:
                    cnt += 1
                k += 1
            wp.atomic_add(scores, h, cnt)
        e += 1


@wp.kernel(enable_backward=False)
def _inliers(points: wp.array(dtype=wp.vec3), normals: wp.array(dtype=wp.vec3), cand: wp.array(dtype=wp.int32),
             model: wp.array(dtype=wp.float64), kind: int, use_normals: int, weight: wp.float64,
             threshold: wp.float64, ref: wp.vec3d, inl: wp.array(dtype=wp.uint8), sums: wp.array(dtype=wp.float64),
             n: int, chunk: int):
    # Inlier flags over the candidates, plus the plane refit's moments of (p - ref):
    # count, sum q (3), sum q q^T (6), accumulated per thread then added atomically.
    i, end = chunk_span(wp.tid(), chunk, n)
    c = wp.float64(0.0)
    s0 = wp.float64(0.0)
    s1 = wp.float64(0.0)
    s2 = wp.float64(0.0)
    m00 = wp.float64(0.0)
    m01 = wp.float64(0.0)
    m02 = wp.float64(0.0)
    m11 = wp.float64(0.0)
    m12 = wp.float64(0.0)
    m22 = wp.float64(0.0)
    while i < end:
        j = cand[i]
        p = wp.vec3d(points[j])
        nv = wp.vec3d()
        if use_normals == 1:
            nv = wp.vec3d(normals[j])
        if _distance(kind, model, 0, p, nv, use_normals, weight) < threshold:
            inl[j] = wp.uint8(1)
            if kind == 0:
                q = p - ref
                c += wp.float64(1.0)
                s0 += q[0]
                s1 += q[1]
                s2 += q[2]
                m00 += q[0] * q[0]
                m01 += q[0] * q[1]
                m02 += q[0] * q[2]
                m11 += q[1] * q[1]
                m12 += q[1] * q[2]
                m22 += q[2] * q[2]
        i += 1
    if kind == 0 and c > wp.float64(0.0):
        wp.atomic_add(sums, 0, c)
        wp.atomic_add(sums, 1, s0)
        wp.atomic_add(sums, 2, s1)
        wp.atomic_add(sums, 3, s2)
        wp.atomic_add(sums, 4, m00)
        wp.atomic_add(sums, 5, m01)
        wp.atomic_add(sums, 6, m02)
        wp.atomic_add(sums, 7, m11)
        wp.atomic_add(sums, 8, m12)
        wp.atomic_add(sums, 9, m22)


@wp.kernel(enable_backward=False)
def _best_hypothesis(models: wp.array(dtype=wp.float64), valid: wp.array(dtype=wp.int32),
                     scores: wp.array(dtype=wp.int32), count: int, best: wp.array(dtype=wp.float64)):
    # One thread: the round's best valid hypothesis (the first of equal scores, as
    # np.argmax), packed as [score, 7 coefficients] so the host reads one array a round.
    bs = int(-1)
    bj = int(0)
    for j in range(count):
        sc = wp.where(valid[j] == 1, scores[j], -1)
        if sc > bs:
            bs = sc
            bj = j
    best[0] = wp.float64(bs)
    for k in range(NCOEF):
        best[1 + k] = models[bj * NCOEF + k]


# ----------------------------------------------------------------------------- host side

class _Engine(ChunkedEngine):
    """Buffers and the round schedule of the RANSAC kernels on one device."""

    def fit(self, kind: str, points: Any, normals: Any, mask: Any, prm: RansacParams) -> RansacResult:
        c = self.cache
        pts = as_points(points)
        p_d = to_device(c, "points", pts, wp.vec3)
        n_all = int(p_d.shape[0])
        use_normals = normals is not None
        if use_normals:
            nrm = as_points(normals, "normals")
            n_d = to_device(c, "normals", nrm, wp.vec3)
            if int(n_d.shape[0]) != n_all:
                raise InputError(f"ransac: {int(n_d.shape[0])} normals for {n_all} points")
        else:
            n_d = c.get("normals_dummy", 1, wp.vec3)
        if mask is not None:
            mk = np.ascontiguousarray(np.asarray(mask).reshape(-1), np.uint8)
            if mk.shape[0] != n_all:
                raise InputError(f"ransac: mask has {mk.shape[0]} entries for {n_all} points")
            m_d = to_device(c, "mask", mk, wp.uint8)
        else:
            m_d = c.get("mask_dummy", 1, wp.uint8)
        k_id = KIND[kind]
        s = SAMPLE_SIZE[kind]
        nk = 7 if kind == "cylinder" else 4
        inl = c.zeros("inliers", n_all, wp.uint8)
        none = RansacResult(np.full(nk, np.nan), np.zeros(n_all, bool), 0, 0.0, 0)
        if n_all == 0:
            return none

        flag = c.get("flag", n_all, wp.int32)
        self._launch(_candidate_flags, n_all, [p_d, n_d, int(use_normals), m_d, int(mask is not None), flag])
        incl, m = inclusive_scan(c, "incl", flag, n_all)
        if m < s:
            return none
        cand = c.get("cand", m, wp.int32)
        self._launch(flagged_positions, n_all, [flag, incl, cand])
        n_sub = min(m, SCORE_POINTS)
        sub_p = c.get("sub_p", n_sub, wp.vec3d)
        sub_n = c.get("sub_n", n_sub if use_normals else 1, wp.vec3d)
        self._launch(_gather_subset, n_sub, [p_d, n_d, int(use_normals), cand, m, sub_p, sub_n])

        weight = wp.float64(prm.normal_distance_weight)
        thr = wp.float64(prm.distance_threshold)
        axis = wp.vec3d(*(prm.axis or (0.0, 0.0, 1.0)))
        seed = wp.uint32(prm.seed & 0xFFFFFFFF)
        per_thread = 256
        best_score, best_model, done, rnd = -1, None, 0, 0
        needed = prm.max_iterations
        while done < min(needed, prm.max_iterations):
            count = min(BATCHES[min(rnd, len(BATCHES) - 1)], prm.max_iterations - done)
            rnd += 1
            models = c.get("models", count * NCOEF, wp.float64)
            valid = c.get("valid", count, wp.int32)
            self._launch(_hypotheses, count, [p_d, n_d, cand, m, k_id, seed, done, wp.float64(prm.radius_min),
                                              wp.float64(min(prm.radius_max, 1e300)), int(prm.axis is not None),
                                              axis, wp.float64(prm.eps_angle), models, valid])
            scores = c.zeros("scores", count, wp.int32)
            blocks = -(-n_sub // per_thread)
            self._launch(_score, count * blocks, [models, valid, k_id, sub_p, sub_n, n_sub, int(use_normals), weight,
                                                  thr, per_thread, scores])
            best = c.get("best", 1 + NCOEF, wp.float64)
            self._launch_single(_best_hypothesis, [models, valid, scores, count, best])
            packed = best.numpy()
            if int(packed[0]) > best_score:
                best_score = int(packed[0])
                best_model = packed[1:1 + nk].copy()
            done += count
            if best_score > 0:
                w = best_score / n_sub
                denom = math.log(max(1e-300, 1.0 - w ** s)) if w < 1 else -math.inf
                needed = 0 if denom == -math.inf else int(math.ceil(math.log(1.0 - prm.probability) / denom))
        if best_model is None or best_score < 0:
            return RansacResult(np.full(nk, np.nan), np.zeros(n_all, bool), 0, 0.0, done)

        model = best_model
        sums = self._select(kind, model, p_d, n_d, cand, m, use_normals, weight, thr, inl)
        if prm.optimize_coefficients:
            model = self._refine(kind, model, sums, pts if isinstance(pts, np.ndarray) else None, p_d)
            inl.zero_()
            self._select(kind, model, p_d, n_d, cand, m, use_normals, weight, thr, inl)
        if kind == "plane" and model[3] < 0:
            model = -model
        mask_h = to_host(inl, n_all).astype(bool)
        k = int(mask_h.sum())
        return RansacResult(np.asarray(model, np.float64), mask_h, k, float(k), done)

    def _select(self, kind, model, p_d, n_d, cand, m, use_normals, weight, thr, inl):
        c = self.cache
        md = c.get("model", NCOEF, wp.float64)
        full = np.zeros(NCOEF)
        full[:len(model)] = model
        md.assign(full)
        sums = c.zeros("sums", 10, wp.float64)
        # Plane moments are taken about the foot of the origin on the plane (well conditioned).
        self._ref_point = np.asarray(model[:3] * -model[3] if kind == "plane" else np.zeros(3), np.float64)
        ref = wp.vec3d(*self._ref_point.tolist())
        self._launch(_inliers, m, [p_d, n_d, cand, md, KIND[kind], int(use_normals), weight, thr, ref, inl, sums],
                     gpu_chunk=64)
        return sums.numpy()

    def _refine(self, kind, model, sums, pts_host, p_d):
        if kind == "plane":
            cnt = sums[0]
            if cnt < 3:
                return model
            mean = sums[1:4] / cnt
            mm = np.array([[sums[4], sums[5], sums[6]], [sums[5], sums[7], sums[8]], [sums[6], sums[8], sums[9]]])
            cov = mm - cnt * np.outer(mean, mean)
            evals, evecs = np.linalg.eigh(cov)
            nrm = evecs[:, 0]
            if nrm @ model[:3] < 0:
                nrm = -nrm
            centre = mean + self._ref_point
            return np.array([*nrm, -nrm @ centre])
        # Spheres and cylinders: Gauss-Newton on the host (float64) over the inliers.
        inl = to_host(self.cache.get("inliers", int(p_d.shape[0]), wp.uint8)).astype(bool)
        if not inl.any():
            return model
        pts = pts_host if pts_host is not None else p_d.numpy().reshape(-1, 3)
        return _gauss_newton(kind, np.asarray(model, np.float64), pts[inl].astype(np.float64))


def _gauss_newton(kind: str, model: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Least-squares refit of a sphere or cylinder ``model`` to its inliers ``p (n, 3)`` float64.

    Gauss-Newton on the geometric residuals ``| |p - c| - r |`` (sphere; unknowns c, r) or
    ``| dist(p, axis) - r |`` (cylinder; the axis point moves across the axis along ``u, w``,
    the axis tilts along ``u, w``, plus r), stopping when every step is below 1e-10.
    The cylinder's axis point is kept at the foot of the inliers' mean on the axis.
    """
    if kind == "sphere":
        if len(p) < 4:
            return model
        c, r = model[:3].copy(), float(model[3])
        for _ in range(10):
            v = p - c
            dist = np.sqrt((v * v).sum(axis=1))
            ok = dist > 1e-12
            jac = np.concatenate([-v[ok] / dist[ok, None], -np.ones((int(ok.sum()), 1))], axis=1)
            step, *_ = np.linalg.lstsq(jac, r - dist[ok], rcond=None)
            c, r = c + step[:3], r + step[3]
            if np.abs(step).max() < 1e-10:
                break
        return np.array([*c, abs(r)])
    if len(p) < 5:
        return model
    pt, ax, r = model[:3].copy(), model[3:6] / np.linalg.norm(model[3:6]), float(model[6])
    for _ in range(15):
        pt = pt + ((p.mean(axis=0) - pt) @ ax) * ax
        u = np.cross(ax, [1.0, 0.0, 0.0] if abs(ax[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(ax, u)
        v = p - pt
        along = v @ ax
        perp = v - along[:, None] * ax
        dist = np.sqrt((perp * perp).sum(axis=1))
        ok = dist > 1e-12
        e = perp[ok] / dist[ok, None]
        eu, ew, a = e @ u, e @ w, along[ok]
        # d dist / d(axis point along u, w) = -e.u, -e.w; d / d(axis tilt along u, w) = -along e.u, -along e.w
        jac = np.stack([-eu, -ew, -a * eu, -a * ew, -np.ones(int(ok.sum()))], axis=1)
        step, *_ = np.linalg.lstsq(jac, r - dist[ok], rcond=None)
        pt = pt + step[0] * u + step[1] * w
        ax = ax + step[2] * u + step[3] * w
        ax /= np.linalg.norm(ax)
        r += step[4]
        if np.abs(step).max() < 1e-10:
            break
    if ax @ model[3:6] < 0:
        ax = -ax
    return np.array([*pt, *ax, abs(r)])


_ENGINES = ThreadEngines()  # per device and thread


def _fit(kind: str, points: Any, normals: Any, params: RansacParams | None, mask: Any, device: str | None
         ) -> RansacResult:
    prm = params or RansacParams()
    dev = resolve_device(device)
    eng = _ENGINES.get(dev)
    if eng is None:
        eng = _ENGINES[dev] = _Engine(dev)
    return eng.fit(kind, points, normals, mask, prm)


def fit_plane(points: Any, params: RansacParams | None = None, normals: Any = None, mask: Any = None,
              device: str | None = None) -> RansacResult:
    """Dominant plane of ``points`` (N, 3); with ``normals`` PCL's SACMODEL_NORMAL_PLANE."""
    return _fit("plane", points, normals, params, mask, device)


def fit_sphere(points: Any, params: RansacParams | None = None, normals: Any = None, mask: Any = None,
               device: str | None = None) -> RansacResult:
    """Best sphere of ``points`` (N, 3); with ``normals`` PCL's SACMODEL_NORMAL_SPHERE."""
    return _fit("sphere", points, normals, params, mask, device)


def fit_cylinder(points: Any, normals: Any, params: RansacParams | None = None, mask: Any = None,
                 device: str | None = None) -> RansacResult:
    """Best cylinder of ``points`` (N, 3) with their ``normals`` (N, 3) (PCL's SACMODEL_CYLINDER)."""
    if normals is None:
        raise InputError("ransac: fit_cylinder needs normals")
    return _fit("cylinder", points, normals, params, mask, device)
