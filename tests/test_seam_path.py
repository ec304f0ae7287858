"""The weld path step: ordering shuffled centre samples into one smooth line, and the local gap along it."""

from __future__ import annotations

import numpy as np

from weldseam.seam._path import along_surface, fit_path, gap_along
from weldseam.seam.params import SeamParams


def _arc(n: int, seed: int = 0, noise: float = 0.0005) -> tuple[np.ndarray, np.ndarray]:
    """``n`` shuffled noisy samples of a 90 deg arc of radius 0.1 m at 1 m depth, and the clean arc."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0.0, np.pi / 2, 2000)
    clean = np.c_[0.1 * np.cos(a), 0.1 * np.sin(a), np.full_like(a, 1.0)]
    t = rng.random(n) * np.pi / 2
    samples = np.c_[0.1 * np.cos(t), 0.1 * np.sin(t), np.ones(n)] + noise * rng.standard_normal((n, 3))
    return samples, clean


def test_shuffled_samples_of_an_arc_give_one_ordered_smooth_path_along_it():
    samples, clean = _arc(600)
    path, pieces = fit_path(samples, SeamParams(), "cpu")
    assert pieces == 1
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert np.allclose(step, 0.001, atol=2e-4)  # resampled every spacing, in order (no back and forth)
    length = step.sum()
    assert 0.95 * (np.pi / 2 * 0.1) < length <= np.pi / 2 * 0.1 + 0.002
    off = np.min(np.linalg.norm(path[:, None, :] - clean[None, :, :], axis=2), axis=1)
    assert np.sqrt(np.mean(off ** 2)) < 0.0005  # smoother than the 0.5 mm sample noise


def test_a_stretch_longer_than_the_bridge_splits_the_path_and_the_longer_piece_wins():
    samples, _ = _arc(600, seed=1)
    ang = np.arctan2(samples[:, 1], samples[:, 0])
    # A 40 mm hole (more than max_bridge, 30 mm) a third of the way along.
    hole = (ang > 0.45) & (ang < 0.45 + 0.04 / 0.1)
    path, pieces = fit_path(samples[~hole], SeamParams(), "cpu")
    assert pieces == 2
    end_angles = np.sort(np.arctan2(path[[0, -1], 1], path[[0, -1], 0]))
    assert end_angles[0] > 0.45 + 0.04 / 0.1 - 0.02  # only the longer piece, beyond the hole
    assert end_angles[1] > np.pi / 2 - 0.05


def test_local_gap_is_the_median_of_the_gaps_near_each_path_sample():
    rng = np.random.default_rng(3)
    path = np.c_[np.linspace(0, 0.1, 101), np.zeros(101), np.ones(101)]
    centres = np.c_[rng.random(300) * 0.08, 0.004 * rng.standard_normal(300), np.ones(300)]
    gaps = np.round(rng.random(300) * 10) * 0.002  # many equal values: ties, even counts
    got = gap_along(path, centres, gaps, "cpu", radius=0.006)
    for k in range(len(path)):
        near = np.linalg.norm(centres - path[k], axis=1) <= 0.006
        want = np.median(gaps[near]) if near.any() else np.median(gaps)
        assert got[k] == want, k
    # Beyond the samples (x > 0.086 m) nothing is near: the overall median.
    assert got[-1] == np.median(gaps)


def test_a_path_end_that_dives_out_of_the_surface_is_cut_off():
    # 100 mm along a plate seen from above (its normal -z, towards the camera), then 30 mm diving
    # 45 deg into it.
    flat = np.c_[np.linspace(0, 0.1, 101), np.zeros(101), np.ones(101)]
    dive = flat[-1] + np.c_[np.linspace(0.001, 0.03, 30), np.zeros(30), np.linspace(0.001, 0.03, 30)]
    path = np.concatenate([flat, dive])
    torch = np.tile([0.0, 0.0, -1.0], (len(path), 1))
    keep = along_surface(path, torch, 35.0)
    assert keep.start == 0 and 98 <= keep.stop <= 106
    assert along_surface(flat, torch[:101], 35.0) == slice(0, 101)   # a path in the surface stays whole
