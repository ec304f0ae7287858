"""The seam pipeline on simulated scenes of every family, on real Kinect clouds and unorganized input."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.cloud import Frame, read_cloud
from weldseam.seam import SeamExtractor, score_seam
from weldseam.seam.evaluate import FamilyScore

WIDE = ["paper_straight", "paper_inclined", "paper_curved", "sphere", "cone", "plates_straight", "plates_curved"]


@pytest.fixture(scope="module")
def extractor():
    return SeamExtractor(device="cpu")


def _family_score(extractor, family, seeds):
    from weldseam.sim import render_scene

    fs = FamilyScore(family)
    for seed in seeds:
        scene = render_scene(family, seed=seed)
        k = scene.frame.intrinsics
        fs.add(extractor(scene.frame), scene.truth, 0.5 * (k.fx + k.fy))
    return fs.row()


@pytest.mark.parametrize("family", WIDE)
def test_wide_gap_families_beat_the_paper_floor(extractor, family):
    row = _family_score(extractor, family, seeds=(0, 1))
    assert row["failures"] == 0, row["reasons"]
    assert row["precision"] >= 0.75, row
    assert row["recall"] >= 0.85, row
    assert row["path_rms_mm"] <= 8.0, row


def test_the_whole_visible_seam_where_one_half_hides_the_others_rim(extractor):
    from weldseam.sim import render_scene

    # Seen from these poses one half hides the other's rim along part of the seam: the
    # occluding half's own rim still carries the weld path there.
    for family, seed in (("cone", 2), ("paper_straight", 0)):
        scene = render_scene(family, seed=seed)
        result = extractor(scene.frame)
        assert result.ok, (family, seed, result.reason)
        k = scene.frame.intrinsics
        s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
        assert s.coverage >= 0.95 and s.path_rms_mm <= 5.0, (family, seed, s)


def test_touching_parts_never_get_a_confident_wrong_seam(extractor):
    from weldseam.sim import render_scene

    # A seam far from the joint is worse than none: a robot would weld the wrong place.
    # Every answer on touching and tight joints lies on the joint; the rest are refusals.
    for family in ("fillet", "lap", "tight_plates"):
        for seed in (0, 1, 2, 3):
            scene = render_scene(family, seed=seed)
            result = extractor(scene.frame)
            if not result.ok:
                assert result.reason
                continue
            k = scene.frame.intrinsics
            s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
            assert s.path_rms_mm <= 5.0, (family, seed, s, result.confidence)


def test_result_matches_the_contract(extractor):
    from weldseam.sim import render_scene

    scene = render_scene("plates_straight", seed=0)
    result = extractor(scene.frame)
    assert result.ok
    out = result.to_json()
    for key in ("status", "seam_points", "path", "frame_id", "timings_ms"):
        assert key in out
    assert 0.0 < out["confidence"] <= 1.0    # an addition to CONTRACTS.md section 1
    assert out["timings_ms"]["total"] > 0
    path = np.asarray(out["path"])
    assert path.shape[1] == 3 and len(path) > 50
    # 1 mm spacing, ordered: consecutive samples 1 mm apart, no jumps back.
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert np.allclose(steps, 0.001, atol=2e-4)
    torch = np.asarray(out["torch_dir"])
    np.testing.assert_allclose(np.linalg.norm(torch, axis=1), 1.0, atol=1e-4)   # JSON keeps 5 digits
    # Torch points out of the material, towards the camera side of the plates.
    assert np.median((torch * -path / np.linalg.norm(path, axis=1, keepdims=True)).sum(1)) > 0.3
    # Seam points are points of the input cloud, not invented ones.
    cloud = scene.frame.valid_points().astype(np.float64)
    sp = np.asarray(out["seam_points"])
    d = np.min(np.linalg.norm(sp[:50, None, :] - cloud[None, :, :], axis=2), axis=1)
    assert d.max() < 1e-5
    assert out["gap_m"] == pytest.approx(scene.truth.gap_m, abs=0.004)


def test_unorganized_input_finds_the_same_seam(extractor):
    from weldseam.sim import render_scene

    scene = render_scene("plates_curved", seed=1)
    pts = scene.frame.valid_points()
    pts = pts[np.random.default_rng(0).permutation(len(pts))]
    result = extractor(Frame(points=pts))
    assert result.ok, result.reason
    k = scene.frame.intrinsics
    s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
    assert s.precision >= 0.8 and s.recall >= 0.8 and s.path_rms_mm <= 5.0


def test_real_kinect_clouds_give_no_seam_or_a_plausible_one(extractor, kinect_clouds):
    for path in kinect_clouds:
        result = extractor(read_cloud(path))
        assert result.status in ("ok", "no_seam"), path.name
        if result.ok:
            # A plausible seam: ordered, on the cloud's surfaces, not longer than the scene.
            assert result.length_m < 2.0 and len(result.seam_points) > 0
        else:
            assert result.reason


def test_nothing_to_find_is_no_seam_not_an_error(extractor):
    from weldseam.cloud.frame import CameraIntrinsics, depth_to_points

    k = CameraIntrinsics(width=160, height=120, fx=140.0, fy=140.0, cx=79.5, cy=59.5)
    v, u = np.mgrid[0:120, 0:160]
    depth = 1.0 / (0.8 + 0.004 * (v - 60))          # a tilted table, nothing on it
    depth += np.random.default_rng(0).normal(0, 0.001, depth.shape)
    result = extractor(Frame(points=depth_to_points(depth, k), intrinsics=k))
    assert result.status == "no_seam" and result.reason
    empty = extractor(Frame(points=np.full((20, 30, 3), np.nan, np.float32)))
    assert empty.status == "no_seam"


@pytest.mark.cuda
def test_cuda_pipeline_agrees_with_cpu(extractor):
    from weldseam.seam.metrics import polyline_distance
    from weldseam.sim import render_scene

    gpu = SeamExtractor(device="cuda:0")
    for family in ("paper_curved", "plates_straight"):
        frame = render_scene(family, seed=1).frame
        a, b = extractor(frame), gpu(frame)
        assert a.status == b.status == "ok", (a.reason, b.reason)
        # Same seam: the two paths lie within half a millimetre of each other.
        assert np.sqrt(np.mean(polyline_distance(b.path, a.path) ** 2)) < 5e-4
        assert abs(len(a.seam_points) - len(b.seam_points)) <= 0.05 * len(a.seam_points) + 2


def test_a_tracked_table_gives_the_searched_result_and_a_moved_camera_searches_again(extractor):
    from weldseam.sim import render_scene

    still = render_scene("paper_curved", seed=3).frame
    moved = render_scene("paper_curved", seed=4).frame  # another camera pose over another table
    stream = SeamExtractor(device="cpu", track_table=True)
    first, second = stream(still), stream(still)
    assert first.debug["table"] == "ransac" and second.debug["table"] == "tracked"
    fresh = extractor(still)
    assert second.status == fresh.status == "ok"
    np.testing.assert_allclose(second.path, fresh.path, atol=1e-5)
    np.testing.assert_allclose(second.seam_points, fresh.seam_points, atol=1e-5)
    after_move = stream(moved)
    assert after_move.debug["table"] == "ransac"
    reference = extractor(moved)
    assert after_move.status == reference.status
    np.testing.assert_allclose(after_move.path, reference.path, atol=1e-5)
