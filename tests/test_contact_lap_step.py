"""A lap's step measured beside its line: the plates' offset, not a plane tilted by the other plate.

Where the upper plate ends short of the lower one, the line's last stretch has the lower plate on
both of its sides; the normals 2-8 px from a step still bend over its edge. Both made the lap
joints of a time-of-flight frame read as 1-3 mm steps between sides 10-30 deg apart, and they
were refused although their contact line lay on the seam.
"""

from __future__ import annotations

import numpy as np

from weldseam.seam._confidence import contact_confidence
from weldseam.seam._contact import _two_surfaces

FOOTPRINT = 0.0025     # m per pixel, a Kinect v2 at 0.9 m
THICKNESS = 0.006      # the upper plate


def _lap(rng: np.random.Generator, side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points and normals of a lap seen from above (camera on +z): the upper plate z = 6 mm over
    ``side * y > 0``, x < 0.15; the lower plate z = 0 on the other side and, past the upper
    plate's end, on both. The line runs along the step's foot (y = 0) and, as a fitted line does,
    20 mm on past the step's end."""
    xy = rng.uniform([-0.05, -0.05], [0.22, 0.05], size=(40000, 2))
    upper = (side * xy[:, 1] > 0) & (xy[:, 0] < 0.15)
    z = np.where(upper, THICKNESS, 0.0) + rng.normal(0.0, 0.0005, len(xy))
    points = np.column_stack([xy, z])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1)) + rng.normal(0.0, 0.02, (len(points), 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    path = np.column_stack([np.arange(0.0, 0.17, 0.001), np.zeros(170), np.zeros(170)])
    return points, normals, path


def test_the_step_beside_a_lap_line_is_the_upper_plates_thickness():
    for side in (1.0, -1.0):  # the upper plate on either side of the line
        points, normals, path = _lap(np.random.default_rng(3), side)
        for band in ((2.0, 8.0), (8.0, 16.0)):
            sides = _two_surfaces(points, normals, path, FOOTPRINT, "cpu", band=band)
            assert abs(sides.lap_step - THICKNESS) <= 0.001, (side, band, sides)
            assert sides.angle <= 5.0 and sides.plane_angle <= 5.0, (side, band, sides)


def test_a_lap_whose_near_normals_bend_over_the_step_is_still_a_lap():
    # The terms of a simulated Kinect v2 lap whose line lay 0.7 mm from the seam: the near band's
    # normals 29.6 deg apart, the far band's 3 deg, its fitted planes 0.5 deg.
    lap = {"side_angle": 29.6, "side_angle_far": 3.0, "plane_angle_far": 0.5, "step_m": 0.0079,
           "step_far_m": 0.0089, "lap_step_m": 0.0079, "lap_step_far_m": 0.0089, "groove_sigma": 15.4, "residual_px": 0.9, "marked": 1.0,
           "marks_per_pixel": 1.0, "balance": 0.49}
    conf, scores, joint = contact_confidence(lap)
    assert joint == "lap" and conf >= 0.4, scores
    # The far band not seen: no evidence of parallel plates.
    unseen = {"side_angle_far": float("nan"), "plane_angle_far": float("nan"), "step_far_m": float("nan"),
              "lap_step_far_m": float("nan")}
    assert contact_confidence(lap | unseen)[0] < 0.4
    # A stereo camera's filled gap on a cylinder (held-out terms): parallel mean normals 8-16 px
    # out, but planes 30 deg apart there.
    assert contact_confidence(lap | {"plane_angle_far": 30.3})[0] < 0.4
    # Two steps, not one: a curved surface beside the line (2.5 mm near, 7.2 mm far).
    assert contact_confidence(lap | {"lap_step_m": 0.0025, "lap_step_far_m": 0.0072})[0] < 0.4
    # The foot lies behind its flanks by about half the step: 1.5 robust sigmas is a lap's, a
    # line standing in front of them (a ridge) is no lap's foot.
    assert contact_confidence(lap | {"groove_sigma": 1.5})[0] >= 0.4
    assert contact_confidence(lap | {"groove_sigma": -0.5})[0] == 0.0


def test_a_time_of_flight_lap_is_found_on_its_step_and_a_stereo_fillet_reports_its_corners_points():
    """Wide profile, development seeds. The Kinect v2 lap read as a 1-2 mm step between sides 11
    deg apart and was refused; the OAK-D fillet's path, on its faces' corner 2-3 mm from the
    rounded data, kept 15 points of the cloud within 2 mm of it (recall 0.08)."""
    from weldseam.seam import SeamExtractor, score_seam
    from weldseam.sim import render_scene

    extractor = SeamExtractor(device="cpu")
    scene = render_scene("lap", seed=740002, camera="kinect_v2", profile="wide")
    result = extractor(scene.frame)
    assert result.ok and result.joint == "lap", result.reason
    k = scene.frame.intrinsics
    s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
    assert s.path_rms_mm <= 2.0 and s.coverage >= 0.9, s

    scene = render_scene("fillet", seed=740002, camera="oak_d", profile="wide")
    result = extractor(scene.frame)
    assert result.ok and result.joint == "fillet", result.reason
    k = scene.frame.intrinsics
    s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
    assert s.path_rms_mm <= 1.5 and s.recall >= 0.7 and s.precision >= 0.7, s
