"""The scoring that the README's Table I and `weldseam eval` report."""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from weldseam.seam.evaluate import FamilyScore, format_failures
from weldseam.seam.metrics import polyline_distance, sample_tolerance, score_seam, torch_error_deg
from weldseam.seam.pipeline import SeamResult


@dataclass
class _Seam:
    centerline: np.ndarray
    visible: np.ndarray
    gap_m: float


@dataclass
class _Truth:
    seams: list


def _straight_truth(gap=0.01, n=101, z=1.0):
    x = np.linspace(-0.05, 0.05, n)
    c = np.stack([x, np.zeros(n), np.full(n, z)], axis=1)
    vis = np.ones(n, dtype=bool)
    vis[:20] = False                       # the first 20 mm are hidden
    return _Truth([_Seam(c, vis, gap)])


def test_tolerance_is_half_gap_plus_max_of_3mm_and_1_5_pixels():
    c = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 3.0]])
    tol = sample_tolerance(c, gap=0.01, focal=500.0)
    assert tol[0] == pytest.approx(0.005 + 0.003)        # 1.5 px at 1 m = 3 mm
    assert tol[1] == pytest.approx(0.005 + 1.5 * 3.0 / 500.0)


def test_rim_points_are_true_positives_and_far_points_false():
    truth = _straight_truth()
    x = np.linspace(-0.03, 0.05, 81)
    rim = np.stack([x, np.full_like(x, 0.005), np.ones_like(x)], axis=1)      # on one rim, gap/2 away
    far = np.array([[0.0, 0.03, 1.0], [0.0, -0.02, 1.0]])                     # 3 cm and 2 cm off
    s = score_seam(np.concatenate([rim, far]), rim - [0, 0.005, 0], truth, focal=500.0)
    assert (s.tp, s.fp) == (81, 2)
    assert s.precision == pytest.approx(81 / 83)
    assert s.recall == pytest.approx(1.0)                  # every visible sample has a rim point near it
    assert s.path_rms_mm == pytest.approx(0.0, abs=1e-6)
    assert s.coverage == pytest.approx(1.0)


def test_missing_half_of_the_visible_seam_halves_recall():
    truth = _straight_truth()
    x = np.linspace(0.0105, 0.05, 40)
    pred = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
    s = score_seam(pred, pred, truth, focal=500.0)
    # Visible samples run from -30 to +50 mm: found are those within tol (8 mm) of x >= 10.5 mm.
    assert 0.55 < s.recall < 0.65
    assert s.fn == s.n_visible - round(s.recall * s.n_visible)
    assert s.precision == 1.0


def test_empty_prediction_scores_zero_and_nan_path():
    s = score_seam(np.zeros((0, 3)), np.zeros((0, 3)), _straight_truth(), focal=500.0)
    assert (s.tp, s.fp, s.precision, s.recall) == (0, 0, 0.0, 0.0)
    assert np.isnan(s.path_rms_mm)


def test_polyline_distance_is_point_to_segment():
    poly = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    d = polyline_distance(np.array([[0.5, 0.3, 0.0], [2.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]), poly)
    np.testing.assert_allclose(d, [0.3, 1.0, np.sqrt(2.0)])


def _line_truth(n=101):
    # A straight seam 100 mm long, 0.8 m in front of the camera, 10 mm gap, all visible.
    c = np.stack([np.linspace(-0.05, 0.05, n), np.zeros(n), np.full(n, 0.8)], axis=1)
    return SimpleNamespace(seams=[SimpleNamespace(centerline=c, gap_m=0.01, visible=np.ones(n, bool))]), c


def test_eval_lists_failed_scenes_and_counts_confident_wrong_seams():
    truth, line = _line_truth()
    fs = FamilyScore("plates_straight")
    right = SeamResult("ok", path=line + [0, 0.001, 0], seam_points=line[::5], confidence=0.9)
    wrong = SeamResult("ok", path=line + [0, 0.02, 0], seam_points=line[::5] + [0, 0.02, 0], confidence=0.8)
    missed = SeamResult("no_seam", reason="the two parts do not face each other")
    for seed, result in ((10, right), (11, wrong), (12, missed)):
        fs.add(result, truth, 600.0, seed=seed)
    row = fs.row()
    assert row["confident_wrong"] == 1 and row["failures"] == 1
    listed = {f["seed"]: f for f in row["failed_scenes"]}
    assert set(listed) == {11, 12}
    assert listed[11]["status"] == "ok" and listed[11]["path_rms_mm"] == pytest.approx(20.0, abs=0.1)
    assert listed[11]["confidence"] == pytest.approx(0.8)
    assert listed[12]["status"] == "no_seam" and listed[12]["path_rms_mm"] is None
    text = format_failures([row])
    assert "seed    11" in text and "seed    12" in text and "do not face each other" in text
    assert format_failures([FamilyScore("x").row()]) == ""


def test_torch_error_is_the_median_angle_to_the_true_torch_direction():
    x = np.linspace(-0.05, 0.05, 101)
    centre = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
    truth = SimpleNamespace(seams=[SimpleNamespace(centerline=centre, torch_dir=np.tile([0.0, 0.0, -1.0], (101, 1)))])
    path = centre[::2] + [0.0, 0.001, 0.0]
    tilt = np.radians(np.where(np.arange(len(path)) < 40, 10.0, 30.0))    # 40 of 51 samples 10 deg off
    torch = np.stack([np.sin(tilt), np.zeros_like(tilt), -np.cos(tilt)], axis=1) * 3.0  # any length
    assert torch_error_deg(path, torch, truth) == pytest.approx(10.0, abs=1e-6)
    assert torch_error_deg(path, -torch, truth) == pytest.approx(170.0, abs=1e-6)  # into the material
    assert torch_error_deg(path, torch[:-1], truth) is None                       # not one per sample
