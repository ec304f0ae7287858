"""Moving sequences: frames stamped at 1/fps, the ground truth moves with the workpiece."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from weldseam.sim import load_truth, render_sequence


def _world(points_cam: np.ndarray, camera_to_world: np.ndarray) -> np.ndarray:
    return points_cam @ camera_to_world[:3, :3].T + camera_to_world[:3, 3]


@pytest.fixture(scope="module")
def frames():
    return list(render_sequence("paper_straight", seed=2, n_frames=4, fps=10.0, speed_mm_s=40.0,
                                angular_speed_deg_s=5.0, noise="none", clutter=2, direction_deg=30.0))


def test_frames_are_stamped_and_counted(frames):
    assert [f.frame.seq for f in frames] == [0, 1, 2, 3]
    assert [f.frame.stamp for f in frames] == [0, 100_000_000, 200_000_000, 300_000_000]
    assert [f.truth.stamp_ns for f in frames] == [f.frame.stamp for f in frames]
    cams = [f.truth.camera_to_world for f in frames]
    assert all(np.array_equal(c, cams[0]) for c in cams)  # the camera stands still


def test_truth_moves_with_the_speed_and_turn(frames):
    poses = [f.truth.workpiece_to_world for f in frames]
    step = np.diff(np.array([p[:2, 3] for p in poses]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), 0.040 / 10.0, rtol=1e-9)
    np.testing.assert_allclose(step / np.linalg.norm(step, axis=1, keepdims=True),
                               [[np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30))]] * 3, atol=1e-9)
    yaw = [np.arctan2(p[1, 0], p[0, 0]) for p in poses]
    np.testing.assert_allclose(np.diff(np.unwrap(yaw)), np.deg2rad(5.0) / 10.0, atol=1e-9)
    # every frame's seam is frame 0's seam carried by the workpiece's motion
    c0 = _world(frames[0].truth.seams[0].centerline, frames[0].truth.camera_to_world)
    for f in frames[1:]:
        moved = poses[f.frame.seq] @ np.linalg.inv(poses[0])
        expected = c0 @ moved[:3, :3].T + moved[:3, 3]
        np.testing.assert_allclose(_world(f.truth.seams[0].centerline, f.truth.camera_to_world), expected,
                                   atol=1e-9)


def test_rendered_workpiece_follows_its_truth(frames):
    first, last = frames[0], frames[-1]
    shift_truth = last.truth.workpiece_to_world[:3, 3] - first.truth.workpiece_to_world[:3, 3]

    def centroid(scene):
        pts = scene.frame.points[(scene.labels == 2) | (scene.labels == 3)]
        return _world(pts[np.isfinite(pts).all(1)], scene.truth.camera_to_world).mean(axis=0)

    shift_seen = centroid(last) - centroid(first)
    assert np.linalg.norm(shift_seen[:2] - shift_truth[:2]) < 0.3 * np.linalg.norm(shift_truth)
    # static clutter stays exactly where it was
    clutter = (first.labels >= 4) & (last.labels >= 4)
    assert clutter.sum() > 50
    np.testing.assert_array_equal(first.frame.points[clutter], last.frame.points[clutter])


def test_sequence_is_deterministic_and_noise_differs_per_frame():
    a = list(render_sequence("plates_straight", seed=7, n_frames=2, clutter=0, speed_mm_s=0.0,
                             angular_speed_deg_s=0.0))
    b = list(render_sequence("plates_straight", seed=7, n_frames=2, clutter=0, speed_mm_s=0.0,
                             angular_speed_deg_s=0.0))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.frame.points, y.frame.points)
    # a still workpiece: same exact depth, independent sensor noise
    np.testing.assert_array_equal(a[0].depth_true, a[1].depth_true)
    assert not np.array_equal(np.nan_to_num(a[0].frame.points), np.nan_to_num(a[1].frame.points))


def test_endless_sequence_goes_back_and_forth():
    it = render_sequence("plates_straight", seed=1, n_frames=None, fps=1.0, speed_mm_s=100.0,
                         angular_speed_deg_s=0.0, noise="none", clutter=0, span_m=0.2)
    xy = np.array([s.truth.workpiece_to_world[:2, 3] for s in itertools.islice(it, 6)])
    travelled = np.linalg.norm(xy - xy[0], axis=1)
    assert travelled.max() <= 0.2 + 1e-9  # never leaves the span
    assert np.all(np.linalg.norm(np.diff(xy, axis=0), axis=1) <= 0.1 + 1e-9)


def test_cli_sequence_writes_one_set_per_frame(tmp_path, capsys):
    from weldseam.cli import main

    out = tmp_path / "seq"
    assert main(["sim", "sequence", "--family", "lap", "--seed", "1", "--frames", "2", "--speed", "20",
                 "--noise", "none", "--out", str(out)]) == 0
    for i in range(2):
        for ext in ("pcd", "gt.json", "labels.png"):
            assert (out / f"frame_{i:06d}.{ext}").exists()
        truth = load_truth(out / f"frame_{i:06d}.pcd")
        assert truth.seq == i and truth.labels is not None
    assert "2 frames" in capsys.readouterr().out


def test_a_frame_is_the_same_whether_or_not_the_workpiece_stood_still_before_it():
    """A still workpiece's frames share their exact render; a frame must not depend on that.
    The clocks put frames 1 and 2 of both sequences at the same instant; in the first the
    workpiece was elsewhere at frame 0."""
    def seq(times):
        it = iter(times)
        return list(render_sequence("paper_curved", seed=5, n_frames=3, fps=10.0, speed_mm_s=40.0,
                                    angular_speed_deg_s=0.0, clutter=1, clock=lambda: next(it)))
    moved, still = seq([0.0, 2.0, 2.0]), seq([2.0, 2.0, 2.0])
    assert not np.array_equal(moved[0].depth_true, moved[1].depth_true, equal_nan=True)
    for i in (1, 2):
        np.testing.assert_array_equal(moved[i].frame.points, still[i].frame.points)
        for a, b in zip(moved[i].truth.seams, still[i].truth.seams):
            np.testing.assert_array_equal(a.visible, b.visible)
            np.testing.assert_array_equal(a.centerline, b.centerline)
    assert not np.array_equal(np.nan_to_num(still[1].frame.points), np.nan_to_num(still[2].frame.points))
