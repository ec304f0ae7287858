"""Label proximity (how long labelled parts run within reach of each other) against a k-d tree."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from _kernels_common import DEVICES, random_cloud
from weldseam.errors import InputError
from weldseam.kernels import LabelProximity


def _oracle(points, labels, queries, radius, k):
    """C[a, b]: queries of label a with a point of label b within radius (scipy, float64)."""
    out = np.zeros((k, k), dtype=np.int64)
    finite = np.isfinite(points).all(1)
    for b in range(k):
        sel = finite & (labels == b)
        if not sel.any():
            continue
        tree = cKDTree(points[sel].astype(np.float64))
        for q in queries:
            a = labels[q]
            if a < 0 or a == b or not finite[q]:
                continue
            if tree.query_ball_point(points[q].astype(np.float64), radius * (1 - 1e-6), return_length=True) > 0:
                out[a, b] += 1
    return out


def _two_plates_and_clutter(seed=0):
    """Two plates 12 mm apart along one edge (a butt joint), a box 10 cm away, NaNs, unlabelled noise."""
    rng = np.random.default_rng(seed)
    u = rng.random((3000, 2))
    a = np.c_[u[:1500, 0] * 0.1, u[:1500, 1] * 0.08, np.full(1500, 1.0)]
    b = np.c_[0.112 + u[1500:, 0] * 0.1, u[1500:, 1] * 0.08, np.full(1500, 1.0)]
    box = np.c_[rng.random(400) * 0.03 + 0.3, rng.random(400) * 0.03, rng.random(400) * 0.03 + 0.97]
    pts = np.concatenate([a, b, box]).astype(np.float32)
    labels = np.r_[np.zeros(1500), np.ones(1500), np.full(400, 2)].astype(np.int32)
    labels[rng.random(len(labels)) < 0.05] = -1
    pts[rng.random(len(pts)) < 0.02] = np.nan
    return pts, labels


@pytest.mark.parametrize("device,parallel", [("cpu", False), ("cpu", True),
                                             pytest.param("cuda:0", None, marks=pytest.mark.cuda)])
def test_counts_match_a_kd_tree(device, parallel):
    pts, labels = _two_plates_and_clutter()
    queries = np.arange(0, len(pts), 3)
    prox = LabelProximity(device, _parallel=parallel)
    for radius in (0.015, 0.05):
        got = prox(pts, labels, queries, radius, 3)
        np.testing.assert_array_equal(got, _oracle(pts, labels, queries, radius, 3))
    # The plates face each other along their 8 cm edges; the box is far from both.
    near = prox(pts, labels, np.arange(len(pts)), 0.02, 3)
    assert near[0, 1] > 50 and near[1, 0] > 50
    assert near[0, 2] == near[2, 0] == near[1, 2] == near[2, 1] == 0
    assert np.all(np.diag(near) == 0)


@pytest.mark.parametrize("device", DEVICES)
def test_random_labels_match_a_kd_tree(device):
    pts = random_cloud(2000, seed=4, scale=(0.2, 0.2, 0.2))
    labels = np.random.default_rng(5).integers(-1, 6, size=len(pts)).astype(np.int32)
    queries = np.random.default_rng(6).choice(len(pts), 500, replace=False)
    got = LabelProximity(device)(pts, labels, queries, 0.01, 6)
    np.testing.assert_array_equal(got, _oracle(pts, labels, queries, 0.01, 6))


@pytest.mark.parametrize("device", DEVICES)
def test_labels_in_a_strip_two_cells_wide_do_not_see_each_other(device):
    # All labels' points within two cells of the radius across x (a strip along y): each label's
    # block in the shared grid then borders the next one's, and only the empty columns between
    # blocks keep a walk in one label's cells from reading its neighbour's points (which do lie
    # within reach there).
    rng = np.random.default_rng(7)
    for n, radius in ((150, 0.012), (300, 0.006)):
        pts = (rng.random((n, 3)) * [2 * radius, 0.5, 0.02] + [0.0, 0.0, 1.0]).astype(np.float32)
        labels = rng.integers(0, 4, size=n).astype(np.int32)
        labels[labels == 3] = -1
        queries = np.arange(n)
        got = LabelProximity(device)(pts, labels, queries, radius, 3)
        want = _oracle(pts, labels, queries, radius, 3)
        assert 0 < want[want > 0].min() and want.sum() < 2 * n  # reach is met often, not always
        np.testing.assert_array_equal(got, want)


def test_bad_arguments_say_what_is_wrong():
    prox = LabelProximity("cpu")
    pts = np.zeros((4, 3), np.float32)
    with pytest.raises(InputError, match="radius"):
        prox(pts, np.zeros(4), [0], 0.0, 2)
    with pytest.raises(InputError, match="n_labels"):
        prox(pts, np.zeros(4), [0], 0.01, 33)
    with pytest.raises(InputError, match="labels for 4 points"):
        prox(pts, np.zeros(3), [0], 0.01, 2)
    with pytest.raises(InputError, match="query indices"):
        prox(pts, np.zeros(4), [4], 0.01, 2)
