"""Joints without a visible gap: T / corner fillet found on its crease, a plain plate refused."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.cloud import CameraIntrinsics, Frame
from weldseam.cloud.frame import depth_to_points
from weldseam.seam import SeamExtractor


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Brute force, point to segment (the test's own geometry, not the metrics module's)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    out = np.full(len(points), np.inf)
    for i, p in enumerate(points):
        t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), 0.0, 1.0)
        out[i] = np.sqrt((((a + t[:, None] * ab) - p) ** 2).sum(1)).min()
    return out


@pytest.fixture(scope="module")
def extractor():
    return SeamExtractor(device="cpu")


def test_t_joints_are_found_on_their_crease_and_never_far_from_it(extractor):
    """Simulated T joints (an upright plate on a base plate, no gap) seen by the Kinect v2 model:
    most get a seam on the inside corner, labelled a fillet; none gets one far from both corners."""
    from weldseam.sim import render_scene

    found = 0
    for seed in (5001, 5004, 5009):
        scene = render_scene("fillet", seed=seed, camera="kinect_v2")
        result = extractor(scene.frame)
        if not result.ok:
            assert result.reason
            continue
        corners = [s.centerline for s in scene.truth.seams]
        d = np.min([_distance_to_polyline(result.path, c) for c in corners], axis=0)
        assert np.sqrt(np.mean(d ** 2)) < 0.005, f"seed {seed}: a confident seam off the corner"
        assert result.joint == "fillet" and result.gap_m == 0.0
        found += 1
    assert found >= 2


def _plate_frame(seed: int) -> Frame:
    """A 20 x 15 cm plate, 8 mm thick, on a table, seen from 0.9 m at 50 degrees by the Kinect v2
    model: flat surfaces and convex edges only, no joint."""
    from weldseam.sim import Renderer, SceneMesh, apply_noise, box, look_at

    intr = CameraIntrinsics(512, 424, 365.5, 365.5, 254.9, 205.4)
    table = box((1.2, 0.8, 0.04), (0.0, 0.0, -0.02), cell=0.1)
    plate = box((0.20, 0.15, 0.008), (0.0, 0.0, 0.004))
    e = np.radians(50.0)
    pose = look_at(np.array([0.9 * np.cos(e), 0.1, 0.9 * np.sin(e)]), np.zeros(3))
    out = Renderer(intr).render([SceneMesh(table, 1), SceneMesh(plate, 2)], pose)
    depth = apply_noise(out.depth, out.normals, intr, "tof", np.random.default_rng(seed))
    return Frame(points=depth_to_points(depth, intr), intrinsics=intr)


def test_a_plain_plate_gets_no_seam(extractor):
    for seed in (0, 1):
        result = extractor(_plate_frame(seed))
        assert result.status == "no_seam", (seed, result.joint, result.confidence, result.length_m)
        assert result.to_json()["path"] == []


def test_a_t_joint_whose_corner_marks_spread_gets_its_seam_within_2_mm():
    """Wide profile, Kinect v2 (development seed): the crease's marks spread over a band of
    pixels below the corner (multipath), their RMS about the line is 2.2 px, and the seam was
    refused although the side planes meet on it; their robust spread (1.3 px) is a band's."""
    from weldseam.seam import score_seam
    from weldseam.sim import render_scene

    scene = render_scene("fillet", seed=740002, camera="kinect_v2", profile="wide")
    result = SeamExtractor(device="cpu")(scene.frame)
    assert result.ok and result.joint == "fillet", result.reason
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    assert score_seam(result.seam_points, result.path, scene.truth, focal).path_rms_mm <= 2.0


def test_crease_and_lap_keys():
    from weldseam.seam._confidence import contact_confidence

    crease = {"side_angle": 87.0, "groove_sigma": 12.0, "corner_px": 0.9, "residual_px": 2.2, "spread_px": 1.3,
              "marked": 0.99, "marks_per_pixel": 1.3, "balance": 0.49, "step_m": 0.01, "step_far_m": 0.03}
    conf, scores, joint = contact_confidence(crease)
    assert joint == "fillet" and conf >= 0.4, scores
    # Marks scattered about the line are no crease, however the planes bend.
    assert contact_confidence(crease | {"spread_px": 2.2})[0] == 0.0
    lap = {"side_angle": 9.0, "side_angle_far": 3.0, "plane_angle_far": 2.0, "groove_sigma": 9.7,
           "residual_px": 1.2, "marked": 1.0, "marks_per_pixel": 1.0, "balance": 0.48, "step_m": 0.007,
           "step_far_m": 0.008, "lap_step_m": 0.007, "lap_step_far_m": 0.008}
    conf, _, joint = contact_confidence(lap)
    assert joint == "lap" and conf >= 0.4
    # A step in the near band only (none 8-16 px out) is an edge beside the line, not a lap.
    assert contact_confidence(lap | {"lap_step_far_m": 0.0009})[0] < 0.4
    # A curved surface beside the line (a tight gap's cylinder, held-out seed 730019): its offset
    # from the near band's plane grows with the square of the distance, 20 mm near and 53 mm far,
    # higher than any lap's step; it was a lap 6.8 mm off the seam at confidence 0.46.
    cylinder = lap | {"side_angle": 16.4, "step_m": 0.0202, "step_far_m": 0.0532, "lap_step_m": 0.0202,
                      "lap_step_far_m": 0.0532, "groove_sigma": 6.0, "residual_px": 1.14, "marked": 0.82,
                      "marks_per_pixel": 0.69, "balance": 0.33}
    assert contact_confidence(cylinder)[0] < 0.4
    assert contact_confidence(cylinder | {"lap_step_far_m": 0.025})[2] == "lap"


def test_a_t_joint_whose_web_face_is_seen_at_grazing_incidence_gets_its_seam_on_the_foot():
    """Wide profile, Kinect v2 (development seed): the web's face drops out at grazing incidence,
    the web is an object of its own and the crease leaves no marks ("fewer than 10 marks" before).
    The base plate ends where the web stands on it: the web's nearest points dropped onto the
    plate's plane give the seam."""
    from weldseam.seam import score_seam
    from weldseam.sim import render_scene

    scene = render_scene("fillet", seed=740014, camera="kinect_v2", profile="wide")
    result = SeamExtractor(device="cpu")(scene.frame)
    assert result.ok and result.joint == "fillet", result.reason
    assert result.debug["evidence"]["foot_offset_px"] <= 2.0
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    assert score_seam(result.seam_points, result.path, scene.truth, focal).path_rms_mm <= 2.0


def test_a_surface_seen_in_front_of_the_plane_is_no_foot():
    from weldseam.seam._confidence import contact_confidence

    foot = {"foot_offset_px": 1.0, "foot_height_m": 0.05, "spread_px": 0.4, "residual_px": 0.4,
            "marked": 1.0, "marks_per_pixel": 1.2}
    conf, scores, joint = contact_confidence(foot)
    assert joint == "fillet" and conf >= 0.9, scores
    # The plane ends its height x cot(elevation) short of where the surface's foot would be: an
    # occluding surface, not one standing on the plane.
    assert contact_confidence(foot | {"foot_offset_px": 6.0})[0] == 0.0
    # Nothing standing a plate's step above the plane: plane noise, no joint.
    assert contact_confidence(foot | {"foot_height_m": 0.0015})[0] == 0.0
