"""Local plane residuals and oriented line means against plain NumPy (and the geometry they find)."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels.line_filter import LineFilter, LineFilterParams
from weldseam.kernels.local_fit import LocalFitParams, LocalPlaneFit

DEVICES = [("cpu", False), ("cpu", True), pytest.param("cuda:0", None, marks=pytest.mark.cuda)]


def _plate_with_groove(seed=0, noise=0.0005):
    """A tilted plane 1 m away seen by a 500 px camera, a groove 4 mm deep along column 30,
    a step down by 2 cm beyond column 50, some invalid pixels."""
    rng = np.random.default_rng(seed)
    h, w = 40, 64
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = 1.0 + 0.2 * (v - 20) / 500.0 + rng.normal(0, noise, (h, w))
    z[:, 30] += 0.004
    z[:, 50:] += 0.02
    pts = np.stack([(u - 32) * z / 500.0, (v - 20) * z / 500.0, z], -1).astype(np.float32)
    pts[rng.random((h, w)) < 0.02] = np.nan
    mask = np.ones((h, w), bool)
    mask[:3, :5] = False
    return pts, mask


def _oracle_fit(pts, mask, prm):
    h, w = mask.shape
    res = np.full((h, w), np.nan)
    nrm = np.full((h, w, 3), np.nan)
    r, st = prm.radius, prm.stride
    for y in range(h):
        for x in range(w):
            p = pts[y, x].astype(np.float64)
            if not mask[y, x] or not np.isfinite(p).all():
                continue
            rows = [yy for yy in range(y - r, y + r + 1, st) if 0 <= yy < h]
            cols = [xx for xx in range(x - r, x + r + 1, st) if 0 <= xx < w]
            win = pts[np.ix_(rows, cols)].reshape(-1, 3).astype(np.float64)
            wm = mask[np.ix_(rows, cols)].reshape(-1)
            q = win[wm & np.isfinite(win).all(1)]
            q = q[np.linalg.norm(q - p, axis=1) <= prm.reach_factor * r * p[2] / prm.focal]
            if len(q) < prm.min_neighbors:
                continue
            c = q.mean(0)
            _, vecs = np.linalg.eigh(np.cov((q - c).T, bias=True))
            n = vecs[:, 0] * (-1.0 if vecs[:, 0] @ p > 0 else 1.0)
            res[y, x] = n @ (c - p)
            nrm[y, x] = n
    return res, nrm


@pytest.mark.parametrize("device,parallel", DEVICES)
@pytest.mark.parametrize("stride", [1, 2])
def test_local_fit_matches_numpy(device, parallel, stride):
    pts, mask = _plate_with_groove()
    prm = LocalFitParams(radius=3 if stride == 1 else 4, focal=500.0, stride=stride)
    out = LocalPlaneFit(device, _parallel=parallel)(pts, mask, prm)
    ref, nref = _oracle_fit(pts, mask, prm)
    assert (np.isnan(out.residual) == np.isnan(ref)).all()
    ok = np.isfinite(ref)
    np.testing.assert_allclose(out.residual[ok], ref[ok], atol=2e-6)
    np.testing.assert_allclose(np.abs((out.normal[ok] * nref[ok]).sum(-1)), 1.0, atol=1e-4)


def test_groove_is_a_ridge_and_the_step_stays_apart():
    """The groove's pixels lie ~4 mm behind their plane; the 2 cm step is beyond the window's
    reach, so neither side of it is pulled into the other's plane."""
    pts, mask = _plate_with_groove(noise=0.0)
    out = LocalPlaneFit("cpu")(pts, mask, LocalFitParams(radius=3, focal=500.0))
    groove = np.nanmedian(out.residual[:, 30])
    flat = np.nanmedian(np.abs(out.residual[:, 10:25]))
    assert groove > 0.003 and flat < 1e-4
    assert np.nanmax(np.abs(out.residual[:, 46:49])) < 1e-3  # next to the step, on its own side
    assert np.nanmax(np.abs(out.residual[:, 52:])) < 1e-4


def _oracle_lines(values, prm):
    h, w = values.shape
    best = np.full((h, w), np.nan)
    best_k = np.full((h, w), -1)
    taps = 2 * prm.half_length + 1
    need = int(np.ceil(prm.min_fraction * taps - 1e-9))
    for y in range(h):
        for x in range(w):
            if not np.isfinite(values[y, x]):
                continue
            for k in range(prm.orientations):  # (min_value is applied by the caller)
                a = np.pi * k / prm.orientations
                vals = []
                for t in range(-prm.half_length, prm.half_length + 1):
                    xx, yy = int(np.rint(x + t * np.cos(a))), int(np.rint(y + t * np.sin(a)))
                    if 0 <= xx < w and 0 <= yy < h and np.isfinite(values[yy, xx]):
                        vals.append(values[yy, xx])
                if len(vals) >= need and (best_k[y, x] < 0 or np.mean(vals) > best[y, x]):
                    best[y, x], best_k[y, x] = np.mean(vals), k
    return best, best_k


@pytest.mark.parametrize("device,parallel", DEVICES)
def test_line_means_match_numpy(device, parallel):
    rng = np.random.default_rng(3)
    vals = rng.normal(0, 1, (30, 41)).astype(np.float32)
    vals[rng.random(vals.shape) < 0.1] = np.nan
    prm = LineFilterParams(half_length=4, orientations=8, min_value=-0.5)
    best, k = LineFilter(device, _parallel=parallel)(vals, prm)
    ref, kref = _oracle_lines(vals, prm)
    ref[vals < -0.5] = np.nan
    kref[vals < -0.5] = -1
    assert (np.isnan(best) == np.isnan(ref)).all()
    ok = np.isfinite(ref)
    np.testing.assert_allclose(best[ok], ref[ok], atol=1e-5)
    assert (k[ok] == kref[ok]).mean() > 0.99  # ties between directions may go either way


def test_a_faint_line_stands_out_of_the_noise():
    """One pixel in three along a diagonal line lies 1.5 sigma high: invisible pixel by pixel,
    the line mean through it is the strongest in the image and points along the line."""
    rng = np.random.default_rng(5)
    vals = rng.normal(0, 1, (60, 60)).astype(np.float32)
    idx = np.arange(5, 55)
    keep = rng.random(len(idx)) < 0.34
    vals[idx[keep], idx[keep]] += 1.5
    best, k = LineFilter("cpu")(vals, LineFilterParams(half_length=10, orientations=8))
    on = best[idx[10:-10], idx[10:-10]]
    off = np.delete(best[15:45, 15:45].ravel(), np.arange(30) * 31)
    assert np.median(on) > np.percentile(off, 95)
    assert np.median(k[idx[10:-10], idx[10:-10]]) == 2  # 45 degrees: direction 2 of 8


def test_bad_parameters_are_input_errors():
    with pytest.raises(InputError):
        LocalFitParams(radius=0)
    with pytest.raises(InputError):
        LineFilterParams(orientations=1)
    with pytest.raises(InputError):
        LocalPlaneFit("cpu")(np.zeros((4, 4, 3)), np.ones((3, 3), bool), LocalFitParams())
