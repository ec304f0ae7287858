"""Plane refit and noise scale on an organized cloud vs NumPy (SVD, sorting) on a noisy table."""

from __future__ import annotations

import numpy as np
import pytest

from _kernels_common import DEVICES
from weldseam.errors import InputError
from weldseam.kernels import PlaneFit

FOCAL = 365.0


def _table(noise_k=0.0015, seed=0):
    """A tilted table 1-1.4 m away seen by a 512 x 424 camera, noise k z^2 along its
    normal, a box standing on it, NaN holes; (points, valid, true plane)."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:424, 0:512]
    rays = np.stack([(u - 256) / FOCAL, (v - 212) / FOCAL, np.ones(u.shape)], -1)
    n = np.array([0.0, -0.5, -1.0]) / np.sqrt(1.25)  # towards the camera, tilted 27 deg
    d = 1.1  # the plane n.p + d = 0 crosses the optical axis at ~1.2 m
    z = -d / (rays @ n)
    pts = rays * z[..., None]
    pts = pts + (noise_k * z ** 2 * rng.standard_normal(z.shape))[..., None] * n
    pts[60:140, 100:230] += 0.06 * n  # a box, far outside any band
    pts = pts.astype(np.float32)
    pts[rng.random(z.shape) < 0.03] = np.nan
    valid = np.isfinite(pts[..., 2])
    valid[::9, ::4] = False
    return pts, valid, np.array([*n, d])


def _band(pts, valid, plane, stride, limit):
    p = pts[::stride, ::stride][valid[::stride, ::stride]].astype(np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    h = p @ plane[:3] + plane[3]
    keep = np.abs(h) < limit(p[:, 2])
    return p[keep], h[keep]


def _svd_plane(p):
    c = p.mean(axis=0)
    n = np.linalg.svd(p - c, full_matrices=False)[2][2]
    out = np.array([*n, -n @ c])
    return -out if out[3] < 0 else out


@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
def test_refit_and_noise_match_numpy(parallel):
    pts, valid, truth = _table()
    rough = truth + np.array([0.003, -0.002, 0.0, 0.002])  # RANSAC-good: a few mm off
    rough[:3] /= np.linalg.norm(rough[:3])
    fit = PlaneFit("cpu", _parallel=parallel)

    count, plane = fit.refit(pts, valid, rough, stride=2, band=0.01)
    sel, _ = _band(pts, valid, rough, 2, lambda z: 0.01)
    assert count == len(sel) > 1000
    np.testing.assert_allclose(plane, _svd_plane(sel), atol=1e-10)
    assert np.degrees(np.arccos(plane[:3] @ truth[:3])) < 0.1  # the box stayed out

    count, r = fit.noise_scale(pts, valid, plane, 2, 0.01)
    sel, h = _band(pts, valid, plane, 2, lambda z: 0.01)
    ratios = np.sort(np.abs(h) / sel[:, 2] ** 2)
    assert count == len(ratios)
    assert abs(r - ratios[(len(ratios) - 1) // 2]) < 1e-7  # the lower middle, to the fine bins' width
    assert abs(1.4826 * r - 0.0015) < 0.0001  # and it is the sensor's k

    k3 = 3 * 1.4826 * r
    count, final = fit.refit(pts, valid, plane, stride=2, band_k=k3, band_min=0.002)
    sel, _ = _band(pts, valid, plane, 2, lambda z: np.maximum(k3 * z ** 2, 0.002))
    assert count == len(sel)
    np.testing.assert_allclose(final, _svd_plane(sel), atol=1e-10)


@pytest.mark.parametrize("device", DEVICES)
def test_empty_band_and_bad_input(device):
    pts, valid, truth = _table()
    far = truth.copy()
    far[3] += 1.0  # a plane a metre away from every pixel
    fit = PlaneFit(device)
    count, plane = fit.refit(pts, valid, far, stride=3, band=0.01)
    assert count == 0 and (plane == far).all()
    count, r = fit.noise_scale(pts, valid, far, 3, 0.01)
    assert count == 0 and np.isnan(r)
    with pytest.raises(InputError, match="mask"):
        fit.refit(pts, valid[:-1], truth, band=0.01)
    with pytest.raises(InputError, match="stride"):
        fit.refit(pts, valid, truth, stride=0, band=0.01)


@pytest.mark.cuda
def test_cpu_and_cuda_agree():
    pts, valid, truth = _table(seed=3)
    a, b = PlaneFit("cpu"), PlaneFit("cuda:0")
    ca, pa = a.refit(pts, valid, truth, stride=2, band=0.01)
    cb, pb = b.refit(pts, valid, truth, stride=2, band=0.01)
    assert ca == cb
    np.testing.assert_allclose(pa, pb, atol=1e-9)
    assert a.noise_scale(pts, valid, pa, 2, 0.01) == b.noise_scale(pts, valid, pa, 2, 0.01)
