"""Ring mean: the values of the targets in an annulus around each query, against NumPy in this file."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels import ring_mean


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)])
@pytest.mark.parametrize("n_targets", [300, 20000])  # pair by pair, and through the grid
def test_ring_mean_averages_the_values_of_the_targets_in_the_annulus(device, n_targets):
    rng = np.random.default_rng(5)
    targets = (rng.random((n_targets, 3)) * 0.1).astype(np.float32)
    values = rng.standard_normal((n_targets, 3)).astype(np.float32)
    values[::17] = np.nan                     # unknown values are left out
    targets[5] = np.nan                       # so are NaN targets
    queries = (rng.random((40, 3)) * 0.1).astype(np.float32)
    queries[3] = np.nan
    count, mean = ring_mean(queries, targets, values, 0.004, 0.012, device=device)
    for i, q in enumerate(queries.astype(np.float64)):
        d = np.linalg.norm(targets.astype(np.float64) - q, axis=1)
        inside = (d >= 0.004) & (d <= 0.012) & np.isfinite(values).all(1)
        assert count[i] == inside.sum(), i
        if inside.any():
            np.testing.assert_allclose(mean[i], values[inside].astype(np.float64).mean(0), atol=2e-5)
        else:
            assert np.isnan(mean[i]).all()
    assert count[3] == 0


def test_ring_mean_needs_an_inner_radius_inside_the_outer():
    with pytest.raises(InputError, match="r_inner"):
        ring_mean(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 0.02, 0.01)
