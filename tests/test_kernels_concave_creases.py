"""The concave-crease kernel against a NumPy formulation of the same test (in this file), on folds
built analytically and on a rendered T joint; and what it finds: valleys, not ridges."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels import concave_creases
from weldseam.kernels.concave_creases import ConcaveCreases

DEVICES = ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)]


def _oracle(points, normals, candidates, mask, focal, step=2, min_turn=0.35, max_convergence=-0.3):
    """Per candidate pixel, over four image directions, the normals' turn and convergence between
    the pixels ``step`` either side (both in the mask, finite normals, closer than 4 footprints per
    pixel apart); the direction of the largest turn decides."""
    ys, xs = np.nonzero(candidates & mask)
    out = np.zeros(mask.shape, dtype=bool)
    if len(ys) == 0:
        return out
    h, w = mask.shape
    best_turn = np.zeros(len(ys))
    best_conv = np.zeros(len(ys))
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y0, x0, y1, x1 = ys - step * dy, xs - step * dx, ys + step * dy, xs + step * dx
        inside = (y0 >= 0) & (y0 < h) & (x0 >= 0) & (x0 < w) & (y1 >= 0) & (y1 < h) & (x1 >= 0) & (x1 < w)
        y0c, x0c, y1c, x1c = (np.clip(y0, 0, h - 1), np.clip(x0, 0, w - 1), np.clip(y1, 0, h - 1),
                              np.clip(x1, 0, w - 1))
        ok = inside & mask[y0c, x0c] & mask[y1c, x1c]
        dp = points[y1c, x1c] - points[y0c, x0c]
        dn = normals[y1c, x1c] - normals[y0c, x0c]
        span = np.linalg.norm(dp, axis=1)
        ok &= np.isfinite(dn).all(1) & (span < 4.0 * (2 * step) * points[ys, xs, 2] / focal)
        turn = np.where(ok, np.linalg.norm(dn, axis=1), 0.0)
        conv = np.where(ok, (dn * dp).sum(1) / np.maximum(span * turn, 1e-12), 0.0)
        better = turn > best_turn
        best_turn = np.where(better, turn, best_turn)
        best_conv = np.where(better, conv, best_conv)
    hit = (best_turn > min_turn) & (best_conv < max_convergence)
    out[ys[hit], xs[hit]] = True
    return out


def _fold(kind: str, width: int = 80, height: int = 60, focal: float = 80.0, slope: float = 0.8,
          angle_deg: float = 30.0, noise: float = 0.0, seed: int = 0):
    """An organized cloud 1 m away folded along a line through the image centre at ``angle_deg``:
    a valley (the fold away from the camera, concave) or a ridge (towards it, convex), with its
    exact normals (towards the camera) and the pixels within 1.5 px of the fold as candidates."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = (u - width / 2) / focal, (v - height / 2) / focal
    a = np.radians(angle_deg)
    across = -np.sin(a) * x + np.cos(a) * y  # signed distance from the fold line (at z = 1)
    sign = 1.0 if kind == "valley" else -1.0
    z = 1.0 - sign * slope * np.abs(across) + noise * np.random.default_rng(seed).normal(size=x.shape)
    points = np.stack([x * z, y * z, z], axis=-1).astype(np.float32)
    # the surface z = 1 - s |across|: gradient of z - 1 + s |across| over (x, y, z), towards the camera
    g = sign * slope * np.sign(across)
    n = np.stack([-np.sin(a) * g, np.cos(a) * g, np.ones_like(z)], axis=-1)
    n = -n / np.linalg.norm(n, axis=-1, keepdims=True)
    candidates = np.abs(across) * focal <= 1.5
    return points, n.astype(np.float32), candidates, np.ones(z.shape, dtype=bool), focal


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 135.0])
def test_a_valley_is_a_concave_crease_and_a_ridge_is_not(device, angle):
    points, normals, cand, mask, focal = _fold("valley", angle_deg=angle)
    hit = concave_creases(points, normals, cand, mask, focal, device=device)
    assert hit[cand].mean() > 0.8 and not hit[~cand].any()
    points, normals, cand, mask, focal = _fold("ridge", angle_deg=angle)
    assert not concave_creases(points, normals, cand, mask, focal, device=device).any()


@pytest.mark.parametrize("parallel", [None, True])
@pytest.mark.parametrize("kind,angle,noise", [("valley", 20.0, 0.002), ("ridge", 60.0, 0.002),
                                              ("valley", 110.0, 0.0), ("valley", 45.0, 0.02)])
def test_the_kernel_equals_the_numpy_formulation_to_the_bit(parallel, kind, angle, noise):
    points, normals, cand, mask, focal = _fold(kind, angle_deg=angle, noise=noise, seed=int(angle))
    rng = np.random.default_rng(1)
    mask &= rng.random(mask.shape) > 0.05  # holes: ends outside the mask do not count
    normals[rng.random(mask.shape) < 0.05] = np.nan
    cand |= rng.random(mask.shape) < 0.05
    expected = _oracle(points, normals, cand, mask, focal)
    got = ConcaveCreases("cpu", _parallel=parallel)(points, normals, cand, mask, focal)
    assert np.array_equal(got, expected)


def test_a_rendered_t_joint_equals_the_numpy_formulation():
    from weldseam.kernels import detect_edges, estimate_normals
    from weldseam.sim import render_scene

    scene = render_scene("fillet", seed=3, camera="kinect_v2")
    points = scene.frame.points
    normals = estimate_normals(points).normals
    edges = detect_edges(points, normals).labels != 0
    mask = np.isin(scene.labels, (2, 3))
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    expected = _oracle(points, normals, edges, mask, focal)
    assert expected.sum() > 20
    assert np.array_equal(concave_creases(points, normals, edges, mask, focal), expected)


@pytest.mark.cuda
def test_cuda_agrees_with_the_cpu():
    points, normals, cand, mask, focal = _fold("valley", angle_deg=30.0, noise=0.005)
    cpu = concave_creases(points, normals, cand, mask, focal, device="cpu")
    gpu = concave_creases(points, normals, cand, mask, focal, device="cuda:0")
    assert (cpu != gpu).sum() <= max(1, int(0.01 * cand.sum()))  # fused multiply-adds on the GPU


def test_bad_input_is_a_clear_error():
    points, normals, cand, mask, focal = _fold("valley")
    with pytest.raises(InputError, match="must match"):
        concave_creases(points, normals[:-1], cand, mask, focal)
    with pytest.raises(InputError, match="focal"):
        concave_creases(points, normals, cand, mask, 0.0)
