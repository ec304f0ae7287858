"""Radius search: centroid shift, radius counts and nearest neighbours vs the reference and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from _kernels_common import DEVICES, random_cloud, small_tabletop
from weldseam.kernels import CentroidShift, CentroidShiftParams, nearest_neighbor, radius_count, voxel_downsample
from weldseam.kernels.radius_search import BRUTE_FORCE_PAIRS
from weldseam.kernels._reference_radius_search import centroid_shift_reference, nearest_neighbor_reference


def _check_shift(out, ref):
    count, centroid, shift, norm = ref
    assert (out.count == count).all()
    has = count > 0
    np.testing.assert_allclose(out.centroid[has], centroid[has], atol=2e-6)
    assert np.isnan(out.centroid[~has]).all()
    assert (out.shift[~has] == 0).all()
    np.testing.assert_allclose(out.shift_norm, norm, atol=2e-6)


@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
def test_centroid_shift_matches_reference(parallel):
    q = random_cloud(2000, 10)
    t = random_cloud(4000, 11)
    for exclude in (False, True):
        cs = CentroidShift(CentroidShiftParams(0.05, exclude_self=exclude), "cpu", _parallel=parallel)
        _check_shift(cs(q, t), centroid_shift_reference(q, t, 0.05, exclude, same_set=False))
        _check_shift(cs(q), centroid_shift_reference(q, q, 0.05, exclude, same_set=True))


@pytest.mark.parametrize("device", DEVICES)
def test_counts_and_nearest_agree_with_kdtree(device):
    q = random_cloud(3000, 12, nan_fraction=0.0)
    t = random_cloud(5000, 13, nan_fraction=0.0)
    tree = cKDTree(t.astype(np.float64))
    r = 0.04
    # radii inside float32 rounding of the boundary could go either way: compare away from it
    expected = np.array([len(x) for x in tree.query_ball_point(q.astype(np.float64), r * (1 - 1e-5))])
    upper = np.array([len(x) for x in tree.query_ball_point(q.astype(np.float64), r * (1 + 1e-5))])
    got = radius_count(q, t, r, device)
    assert ((got >= expected) & (got <= upper)).all()
    dist, idx = nearest_neighbor(q, t, r, device)
    d_ref, i_ref = tree.query(q.astype(np.float64), distance_upper_bound=r)
    found = np.isfinite(d_ref)
    assert (idx[found] == i_ref[found]).all()
    np.testing.assert_allclose(dist[found], d_ref[found], atol=1e-6)
    assert (idx[~found] == -1).all() and np.isinf(dist[~found]).all()


def test_nearest_neighbor_matches_reference_with_nan_and_ties():
    t = np.array([[0, 0, 0], [0.01, 0, 0], [np.nan, 0, 0], [0.02, 0, 0]], np.float32)
    q = np.array([[0.005, 0, 0], [0.5, 0, 0], [np.nan, 1, 1], [0.019, 0, 0]], np.float32)
    dist, idx = nearest_neighbor(q, t, 0.02, "cpu")
    d_ref, i_ref = nearest_neighbor_reference(q, t, 0.02)
    assert idx.tolist() == i_ref.tolist() == [0, -1, -1, 3]  # the tie at 0.005 goes to the lower index
    np.testing.assert_allclose(dist[idx >= 0], d_ref[i_ref >= 0], atol=1e-7)


@pytest.mark.parametrize("parallel", [False, True], ids=["cpu-plan", "cuda-plan"])
def test_small_sets_match_reference(parallel):
    """Paths and rim pairs (tens to hundreds of points) are searched pair by pair, without a grid."""
    q = random_cloud(60, 20)
    t = random_cloud(200, 21)
    assert len(q) * len(t) <= BRUTE_FORCE_PAIRS
    for exclude in (False, True):
        cs = CentroidShift(CentroidShiftParams(0.08, exclude_self=exclude), "cpu", _parallel=parallel)
        _check_shift(cs(q, t), centroid_shift_reference(q, t, 0.08, exclude, same_set=False))
        _check_shift(cs(t), centroid_shift_reference(t, t, 0.08, exclude, same_set=True))
        assert cs._engine.grid.n == 0  # no grid was built
    dist, idx = nearest_neighbor(q, t, 0.08, "cpu")
    d_ref, i_ref = nearest_neighbor_reference(q, t, 0.08)
    assert (idx == i_ref).all() and (idx >= 0).any() and (idx < 0).any()
    np.testing.assert_allclose(dist[idx >= 0], d_ref[idx >= 0], atol=1e-6)


def test_far_targets_use_hashed_columns():
    q = random_cloud(1500, 14)
    t = random_cloud(3000, 15)
    t[7] = [2e4, -3e4, 5.0]  # the dense column table would need ~10^13 entries
    cs = CentroidShift(CentroidShiftParams(0.05), "cpu")
    _check_shift(cs(q, t), centroid_shift_reference(q, t, 0.05))
    assert cs._engine.grid.view.dense == 0


def test_max_neighbors_caps_the_count():
    q = random_cloud(1000, 16, nan_fraction=0.0)
    full = CentroidShift(CentroidShiftParams(0.08), "cpu")(q)
    capped = CentroidShift(CentroidShiftParams(0.08, max_neighbors=5), "cpu")(q)
    assert (capped.count == np.minimum(full.count, 5)).all()


@pytest.mark.parametrize("device", DEVICES)
def test_edge_points_of_a_plate_shift_inwards(device):
    """The paper's cue: on a flat plate the shift is ~0 inside and ~r/2 at the border."""
    g = np.stack(np.meshgrid(np.arange(0, 0.2, 0.002), np.arange(0, 0.1, 0.002)), -1).reshape(-1, 2)
    plate = np.c_[g, np.full(len(g), 1.0)].astype(np.float32)
    out = CentroidShift(CentroidShiftParams(0.0105), device)(plate)  # no lattice point at exactly r
    inner = (g[:, 0] > 0.02) & (g[:, 0] < 0.18) & (g[:, 1] > 0.02) & (g[:, 1] < 0.08)
    corner = (g[:, 0] == 0) & (g[:, 1] == 0)
    assert out.shift_norm[inner].max() < 1e-5
    assert 0.004 < out.shift_norm[corner][0] < 0.008
    side = out.shift[(g[:, 0] == 0) & inner.__invert__() & (g[:, 1] > 0.02) & (g[:, 1] < 0.08)]
    assert (side[:, 0] > 0.003).all()  # the left border's centroid lies to its right


@pytest.mark.cuda
def test_cpu_and_cuda_agree():
    v = voxel_downsample(small_tabletop(320, 240), 0.005, "cpu").centroids
    a = CentroidShift(CentroidShiftParams(0.01), "cpu")(v)
    b = CentroidShift(CentroidShiftParams(0.01), "cuda:0")(v)
    assert (a.count == b.count).all()
    np.testing.assert_allclose(a.shift, b.shift, atol=1e-6)
    da, ia = nearest_neighbor(v[::3], v[1::3], 0.01, "cpu")
    db, ib = nearest_neighbor(v[::3], v[1::3], 0.01, "cuda:0")
    assert (ia == ib).all()
    small_q, small_t = v[:40], v[40:400]  # the pair-by-pair plan
    da, ia = nearest_neighbor(small_q, small_t, 0.05, "cpu")
    db, ib = nearest_neighbor(small_q, small_t, 0.05, "cuda:0")
    assert (ia == ib).all() and (ia >= 0).any()
    np.testing.assert_allclose(da, db, atol=1e-6)


def test_back_to_back_searches_over_new_targets_each_match_brute_force():
    """A stream reuses one engine: the same query count and launch shape every frame, the grid
    rebuilt in place over other targets and another radius. Each answer is its own frame's."""
    rng = np.random.default_rng(11)
    queries = rng.uniform(-0.1, 0.1, (300, 3)).astype(np.float32)
    for frame in range(4):
        targets = rng.uniform(-0.1, 0.1, (2000 + 500 * frame, 3)).astype(np.float32)
        radius = 0.01 + 0.004 * frame
        d, idx = nearest_neighbor(queries, targets, radius)
        dist = np.linalg.norm(queries[:, None, :].astype(np.float64) - targets[None].astype(np.float64), axis=2)
        best = dist.argmin(axis=1)
        within = dist[np.arange(len(queries)), best] <= radius
        np.testing.assert_array_equal(idx >= 0, within)
        np.testing.assert_allclose(d[within], dist[np.arange(len(queries)), best][within], atol=1e-6)
