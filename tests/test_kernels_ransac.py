"""RANSAC: accuracy on noisy synthetic shapes, determinism, and agreement with the reference."""

from __future__ import annotations

import numpy as np
import pytest

from _kernels_common import DEVICES, small_tabletop
from weldseam.kernels import RansacParams, fit_cylinder, fit_plane, fit_sphere
from weldseam.kernels._reference_ransac import ransac_reference
from weldseam.kernels.ransac import _Engine


def _noisy_plane(seed=0, n=20000, outliers=8000, sigma=0.001):
    rng = np.random.default_rng(seed)
    nrm = np.array([0.15, -0.3, -1.0])
    nrm /= np.linalg.norm(nrm)
    d = 0.85
    xy = rng.uniform(-0.4, 0.4, (n, 2))
    z = -(nrm[0] * xy[:, 0] + nrm[1] * xy[:, 1] + d) / nrm[2]
    pts = np.c_[xy, z] + rng.normal(0, sigma, (n, 3))
    out = rng.uniform(-0.4, 0.4, (outliers, 3)) + [0, 0, 0.9]
    return np.r_[pts, out].astype(np.float32), nrm, d


def _noisy_sphere(seed=1):
    rng = np.random.default_rng(seed)
    c, r = np.array([0.05, -0.02, 0.9]), 0.06
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pts = c + r * u + rng.normal(0, 0.0007, (4000, 3))
    return np.r_[pts, rng.uniform(-0.15, 0.15, (2000, 3)) + c].astype(np.float32), c, r


def _noisy_cylinder(seed=2):
    rng = np.random.default_rng(seed)
    ax = np.array([0.3, 1.0, 0.2])
    ax /= np.linalg.norm(ax)
    pt, r = np.array([0.02, 0.0, 1.0]), 0.035
    e1 = np.cross(ax, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ax, e1)
    th = rng.uniform(0, 2 * np.pi, 5000)
    radial = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
    pts = pt + rng.uniform(-0.1, 0.1, 5000)[:, None] * ax + r * radial + rng.normal(0, 0.0005, (5000, 3))
    nrm = radial + rng.normal(0, 0.02, (5000, 3))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    out = rng.uniform(-0.12, 0.12, (1500, 3)) + pt
    out_n = rng.normal(size=(1500, 3))
    out_n /= np.linalg.norm(out_n, axis=1)[:, None]
    return np.r_[pts, out].astype(np.float32), np.r_[nrm, out_n].astype(np.float32), pt, ax, r


@pytest.mark.parametrize("device", DEVICES)
def test_plane_within_one_degree_and_one_millimetre(device):
    pts, nrm, d = _noisy_plane()
    res = fit_plane(pts, RansacParams(), device=device)
    assert res.found
    angle = np.degrees(np.arccos(min(1.0, abs(res.model[:3] @ nrm))))
    assert angle < 1.0
    assert abs(res.model[3] - d) < 0.001 and res.model[3] > 0  # oriented towards the sensor origin
    assert 19000 < res.n_inliers < 21000 and res.inliers[:20000].mean() > 0.95


@pytest.mark.parametrize("device", DEVICES)
def test_sphere_and_cylinder_radius_within_one_millimetre(device):
    pts, c, r = _noisy_sphere()
    res = fit_sphere(pts, RansacParams(radius_min=0.02, radius_max=0.2), device=device)
    assert abs(res.model[3] - r) < 0.001 and np.linalg.norm(res.model[:3] - c) < 0.001
    pts, nrm, pt, ax, r = _noisy_cylinder()
    res = fit_cylinder(pts, nrm, RansacParams(radius_min=0.01, radius_max=0.1), device=device)
    assert abs(res.model[6] - r) < 0.001
    assert np.degrees(np.arccos(min(1.0, abs(res.model[3:6] @ ax)))) < 1.0
    off = res.model[:3] - pt
    assert np.linalg.norm(off - (off @ ax) * ax) < 0.001  # the axis passes through the true axis


@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
def test_same_hypotheses_and_model_as_the_reference(parallel):
    cases = [("plane", _noisy_plane()[0], None, RansacParams()),
             ("sphere", _noisy_sphere()[0], None, RansacParams(radius_min=0.02, radius_max=0.2, seed=7)),
             ("cylinder", *_noisy_cylinder()[:2], RansacParams(radius_min=0.01, radius_max=0.1))]
    for kind, pts, nrm, prm in cases:
        res = _Engine("cpu", parallel).fit(kind, pts, nrm, None, prm)
        model, inliers, iters = ransac_reference(kind, pts, nrm, None, prm.distance_threshold, prm.max_iterations,
                                                 prm.seed, prm.probability, prm.normal_distance_weight,
                                                 prm.radius_min, prm.radius_max, prm.axis, prm.eps_angle)
        assert res.iterations == iters
        if kind == "cylinder":  # the same axis line and radius (a point anywhere on the axis will do)
            assert abs(res.model[3:6] @ model[3:6]) > 1 - 1e-12
            off = res.model[:3] - model[:3]
            assert np.linalg.norm(off - (off @ model[3:6]) * model[3:6]) < 1e-7
            assert abs(res.model[6] - model[6]) < 1e-7
        else:
            np.testing.assert_allclose(res.model, model, atol=1e-7)
        assert (res.inliers != inliers).sum() <= 2


def test_seeded_and_deterministic():
    pts = _noisy_plane(sigma=0.003)[0]
    a = fit_plane(pts, RansacParams(seed=3), device="cpu")
    b = fit_plane(pts, RansacParams(seed=3), device="cpu")
    assert (a.model == b.model).all() and (a.inliers == b.inliers).all()
    c = fit_plane(pts, RansacParams(seed=4, optimize_coefficients=False), device="cpu")
    d = fit_plane(pts, RansacParams(seed=3, optimize_coefficients=False), device="cpu")
    assert not np.allclose(c.model, d.model, atol=1e-9)  # another seed draws other samples


def test_axis_constraint_mask_and_normals():
    pts = small_tabletop().reshape(-1, 3)
    table = fit_plane(pts, device="cpu")
    up = table.model[:3]
    # a plane perpendicular to the x axis does not exist in the scene except the box/plate sides
    side = fit_plane(pts, RansacParams(axis=(1.0, 0.0, 0.0), eps_angle=np.radians(10)), device="cpu")
    if side.found:
        assert np.degrees(np.arccos(abs(side.model[0]))) <= 10.0 + 1e-6
    # masking the table away finds another plane (the box top, the groove's plates, ...)
    other = fit_plane(pts, mask=~table.inliers, device="cpu")
    assert other.found and not (other.inliers & table.inliers).any()
    assert abs(other.model[:3] @ up) < 0.99 or abs(other.model[3] - table.model[3]) > 0.01
    # SACMODEL_NORMAL_PLANE: with normals pointing along the plane normal the result is the same plane
    nrm = np.tile(up.astype(np.float32), (len(pts), 1))
    with_n = fit_plane(pts, normals=nrm, device="cpu")
    assert abs(with_n.model[:3] @ up) > 0.9999


def test_degenerate_inputs():
    assert not fit_plane(np.zeros((2, 3), np.float32), device="cpu").found
    assert not fit_plane(np.full((100, 3), np.nan, np.float32), device="cpu").found
    line = np.c_[np.linspace(0, 1, 100), np.zeros(100), np.ones(100)].astype(np.float32)
    res = fit_plane(line, RansacParams(max_iterations=50), device="cpu")
    assert not res.found and res.iterations == 50


@pytest.mark.cuda
def test_cpu_and_cuda_agree():
    pts = _noisy_plane()[0]
    a = fit_plane(pts, device="cpu")
    b = fit_plane(pts, device="cuda:0")
    np.testing.assert_allclose(a.model, b.model, atol=1e-6)
    assert (a.inliers != b.inliers).sum() <= 5
