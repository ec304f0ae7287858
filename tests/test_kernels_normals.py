"""Integral-image normals vs the NumPy reference (PCL's algorithm) and analytic surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from _kernels_common import DEVICES, kinect_points, small_tabletop
from weldseam.cloud.frame import CameraIntrinsics, depth_to_points
from weldseam.kernels import NormalEstimation, NormalParams, estimate_normals
from weldseam.kernels._reference_normals import normals_reference


def _angles_deg(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def _assert_matches_reference(res, pts, prm):
    n_ref, c_ref = normals_reference(pts, prm.method, prm.smoothing_size, prm.max_depth_change_factor,
                                     prm.depth_dependent_smoothing)
    defined = np.isfinite(n_ref[..., 0])
    assert (np.isfinite(res.normals[..., 0]) == defined).all()  # same windows, same holes
    ang = _angles_deg(res.normals[defined], n_ref[defined])
    # float32 rounding only (arccos of 1 - 1 ulp is 0.028 deg); the reference uses LAPACK's eigh
    assert np.quantile(ang, 0.999) < 0.05 and ang.max() < 2.0
    if prm.method == "covariance":
        np.testing.assert_allclose(res.curvature[defined], c_ref[defined], atol=1e-5)
    else:
        assert np.isnan(res.curvature).all()


@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
@pytest.mark.parametrize("method", ["covariance", "average_3d_gradient"])
def test_tabletop_matches_reference(parallel, method):
    pts = small_tabletop()
    for prm in (NormalParams(method=method), NormalParams(method=method, smoothing_size=5.0,
                                                          depth_dependent_smoothing=False)):
        _assert_matches_reference(NormalEstimation(prm, "cpu", _parallel=parallel)(pts), pts, prm)


@pytest.mark.parametrize("device", DEVICES)
def test_kinect_matches_reference(device, kinect_clouds):
    pts = np.ascontiguousarray(kinect_points(str(kinect_clouds[0]), 1)[100:300, 150:450])
    prm = NormalParams()
    _assert_matches_reference(NormalEstimation(prm, device)(pts), pts, prm)


def _tilted_plane(width=120, height=100):
    cam = CameraIntrinsics(width, height, 110.0, 110.0, width / 2, height / 2)
    n = np.array([0.3, -0.4, -1.0])
    n /= np.linalg.norm(n)  # faces the camera
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, float)], -1)
    t = 1.0 / -(d @ n)  # plane n.p = -1
    return depth_to_points(t.astype(np.float32), cam), n


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", ["covariance", "average_3d_gradient"])
def test_plane_normal_is_exact_and_faces_the_camera(device, method):
    pts, n = _tilted_plane()
    res = estimate_normals(pts, NormalParams(method=method), device)
    ok = np.isfinite(res.normals[..., 0])
    assert ok.sum() > 0.5 * ok.size
    assert np.isnan(res.normals[:10]).all() and np.isnan(res.normals[:, -10:]).all()  # the ignored border
    assert _angles_deg(res.normals[ok], n).max() < 0.05
    assert ((res.normals[ok] * pts[ok]).sum(-1) < 0).all()
    if method == "covariance":
        assert res.curvature[ok].max() < 1e-4


def test_windows_do_not_cross_depth_jumps():
    pts, _ = _tilted_plane()
    pts = pts.copy()
    pts[:, 60:, 2] += 0.3  # a step: the right half 30 cm further
    pts[:, 60:, :2] *= ((pts[:, 60:, 2] / (pts[:, 60:, 2] - 0.3))[..., None])
    res = estimate_normals(pts, NormalParams(), "cpu")
    # pixels right at the jump get no normal; a few pixels away the small window still fits one side
    assert np.isnan(res.normals[20:80, 58:62]).all()
    assert np.isfinite(res.normals[20:80, 52:56, 0]).all()
    assert res.curvature[20:80, 52:56].max() < 1e-3


def test_bad_input():
    from weldseam.errors import InputError

    with pytest.raises(InputError):
        estimate_normals(np.zeros((100, 3), np.float32))
    with pytest.raises(InputError):
        NormalParams(method="pca")
    with pytest.raises(InputError):
        NormalParams(border_policy="mirror")


@pytest.mark.cuda
def test_cpu_and_cuda_agree():
    pts = small_tabletop(320, 240)
    a = estimate_normals(pts, NormalParams(), "cpu")
    b = estimate_normals(pts, NormalParams(), "cuda:0")
    ok = np.isfinite(a.normals[..., 0])
    assert (ok == np.isfinite(b.normals[..., 0])).all()
    assert np.quantile(_angles_deg(a.normals[ok], b.normals[ok]), 0.999) < 0.05


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
def test_mask_limits_which_pixels_get_a_normal(device, parallel):
    pts = small_tabletop()
    h, w = pts.shape[:2]
    rng = np.random.default_rng(3)
    mask = rng.random((h, w)) < 0.3
    prm = NormalParams()
    n_ref, _ = normals_reference(pts, prm.method, prm.smoothing_size, prm.max_depth_change_factor,
                                 prm.depth_dependent_smoothing)
    res = NormalEstimation(prm, device, _parallel=parallel if device == "cpu" else None)(pts, mask=mask)
    defined = np.isfinite(n_ref[..., 0]) & mask
    assert (np.isfinite(res.normals[..., 0]) == defined).all()     # nothing outside the mask
    assert defined.sum() > 0.1 * h * w
    assert np.quantile(_angles_deg(res.normals[defined], n_ref[defined]), 0.999) < 0.05
