"""The weld path's local line fit sums, for each path sample, over the centres within reach of it.

Each sample of the path is a Gaussian-weighted straight-line fit of the seam centres against their
arc length. Summing only over the centres within 12 sigmas of a chunk of samples (the rest weigh
less than exp(-72) of a nearer one) must give the fit over all of them: checked here against a
direct weighted least-squares line per sample, on centres with a hole the path bridges.
"""

from __future__ import annotations

import numpy as np

from weldseam.seam._path import _local_linear


def _direct(samples: np.ndarray, t: np.ndarray, weights: np.ndarray, g: float, sigma: float) -> np.ndarray:
    w = weights * np.exp(-0.5 * ((t - g) / sigma) ** 2)
    a = np.stack([np.ones_like(t), t - g], 1)
    sw = np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(a * sw, samples * sw, rcond=None)
    return coef[0]      # the line's value at g


def test_the_windowed_fit_is_the_fit_over_all_centres():
    rng = np.random.default_rng(7)
    t = np.sort(np.concatenate([rng.uniform(0.0, 0.12, 1500), rng.uniform(0.16, 0.30, 1500)]))  # a 40 mm hole
    samples = np.stack([t, 0.01 * np.sin(30 * t), 0.8 + 0.0005 * rng.normal(size=len(t))], 1)
    weights = rng.uniform(0.5, 1.0, len(t))
    grid = np.arange(0.0, 0.30, 0.001)
    sigma = 0.003
    shuffle = rng.permutation(len(t))   # the centres come in no particular order
    curve, support = _local_linear(samples[shuffle], t[shuffle], weights[shuffle], grid, sigma)
    beside = np.abs(grid[:, None] - t[None]).min(1) <= 4 * sigma   # the hole's middle has no support to speak of
    expected = np.array([_direct(samples, t, weights, g, sigma) for g in grid[beside]])
    assert np.abs(curve[beside] - expected).max() < 1e-9
    assert np.allclose(support, (weights[None] * np.exp(-0.5 * ((t[None] - grid[:, None]) / sigma) ** 2)).sum(1),
                       rtol=1e-9, atol=1e-300)
