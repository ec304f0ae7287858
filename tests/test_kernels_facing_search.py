"""The facing search (nearest across, centroid shift along) of two halves against a k-d tree."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from weldseam.errors import InputError
from weldseam.kernels.facing_search import FacingSearch


def _halves(seed=0, gap=0.012):
    """Two plates ``gap`` apart along one edge, with a few NaN points and a far stray point."""
    rng = np.random.default_rng(seed)
    u = rng.random((4000, 2))
    a = np.c_[u[:2000, 0] * 0.1, u[:2000, 1] * 0.08, 1.0 + 0.001 * rng.standard_normal(2000)]
    b = np.c_[0.1 + gap + u[2000:, 0] * 0.1, u[2000:, 1] * 0.08, 1.0 + 0.001 * rng.standard_normal(2000)]
    a, b = a.astype(np.float32), b.astype(np.float32)
    a[rng.random(len(a)) < 0.02] = np.nan
    b[rng.random(len(b)) < 0.02] = np.nan
    b[7] = (5.0, 5.0, 5.0)
    return a, b


def _oracle(own, other, across, along):
    """(distance, index, shift) of each ``own`` point: scipy in float64, ties to the lower index."""
    own64, other64 = own.astype(np.float64), other.astype(np.float64)
    ok_other = np.flatnonzero(np.isfinite(other64).all(1))
    ok_own = np.flatnonzero(np.isfinite(own64).all(1))
    t_other, t_own = cKDTree(other64[ok_other]), cKDTree(own64[ok_own])
    dist = np.full(len(own), np.inf)
    idx = np.full(len(own), -1)
    shift = np.zeros((len(own), 3))
    for i in ok_own:
        d, k = t_other.query(own64[i], distance_upper_bound=across)
        if not np.isfinite(d):
            continue
        dist[i], idx[i] = d, ok_other[k]
        nb = ok_own[t_own.query_ball_point(own64[i], along)]
        shift[i] = own64[nb].mean(0) - own64[i]
    return dist, idx, shift


@pytest.mark.parametrize("device,parallel", [("cpu", False), ("cpu", True),
                                             pytest.param("cuda:0", None, marks=pytest.mark.cuda)])
def test_nearest_across_and_shift_along_match_a_kd_tree(device, parallel):
    a, b = _halves()
    search = FacingSearch(device, _parallel=parallel)
    for across, along in ((0.03, 0.01), (0.015, 0.02)):
        ra, rb = search(a, b, across, along)
        for got, own, other in ((ra, a, b), (rb, b, a)):
            dist, idx, shift = _oracle(own, other, across, along)
            # Points whose nearest distance sits on the radius (float32 vs float64) are left out.
            clear = np.abs(np.where(np.isfinite(dist), dist, 1.0) - across) > 1e-5
            np.testing.assert_array_equal(got.index[clear] >= 0, idx[clear] >= 0)
            found = clear & (idx >= 0)
            np.testing.assert_allclose(got.distance[found], dist[found], atol=2e-6)
            # The nearest index may differ only between (float32-)equidistant points.
            same = got.index[found] == idx[found]
            assert same.mean() > 0.99
            np.testing.assert_allclose(got.shift[found], shift[found], atol=2e-4)
            assert np.all(got.shift[~(got.index >= 0)] == 0)
        # The plates face each other along their edges only: about a quarter of each plate
        # lies within 3 cm of the other at a 12 mm gap.
        if across == 0.03:
            share = np.mean(ra.index >= 0)
            assert 0.1 < share < 0.3, share


def test_an_empty_half_finds_nothing():
    a, _ = _halves()
    ra, rb = FacingSearch("cpu")(a, np.zeros((0, 3), np.float32), 0.03, 0.01)
    assert np.all(ra.index == -1) and np.all(np.isinf(ra.distance)) and len(rb.index) == 0


def test_radii_must_be_positive():
    a, b = _halves()
    with pytest.raises(InputError, match="across radius"):
        FacingSearch("cpu")(a, b, 0.0, 0.01)
    with pytest.raises(InputError, match="along radius"):
        FacingSearch("cpu")(a, b, 0.03, float("nan"))
