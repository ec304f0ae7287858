"""A lap's seam lies at the foot of its step, on the lower plate: which plate is the lower one.

The two side planes fitted beside a lap's step are 5-10 deg apart (the sensor's noise, the plates'
own flatness). The lower plate is the one farther along the camera's rays through the seam; the
planes' distances from the camera tell it only where they are parallel.
"""

from __future__ import annotations

import numpy as np

from weldseam.cloud import Frame
from weldseam.seam import SeamExtractor, score_seam
from weldseam.seam._contact import _lower_first


def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])


def test_the_lower_plate_is_the_farther_one_along_the_ray_through_the_seam():
    # Camera at the origin looking along +z; the upper plate 7 mm nearer than the lower one at
    # the seam (0.1 m off the axis), the two normals 8.4 deg apart. The lower plane passes
    # nearer to the camera's origin (|n . c| 0.392 against 0.399 m), yet it is the lower one.
    toward_camera = np.array([0.0, 0.0, -1.0])
    lower = (np.array([0.1, 0.0, 0.400]), _rot_y(-4.2) @ toward_camera)
    upper = (np.array([0.1, 0.0, 0.393]), _rot_y(4.2) @ toward_camera)
    assert abs(lower[1] @ lower[0]) < abs(upper[1] @ upper[0])   # what fooled the old test
    path = np.array([[0.1, y, 0.3965] for y in np.linspace(-0.05, 0.05, 11)])
    for planes in ((lower, upper), (upper, lower)):
        first, second = _lower_first(planes, path)
        assert first is lower and second is upper


def test_lap_joints_get_their_seam_at_the_foot_of_the_step():
    from weldseam.sim import render_scan, render_scene

    # A Kinect v2 frame and a merged scan whose lap seams were drawn at the upper plate's
    # height (6 mm above the foot: the upper plate taken for the lower one), or not at all.
    extractor = SeamExtractor(device="cpu")
    scene = render_scene("lap", seed=740007, camera="kinect_v2", profile="wide")
    result = extractor(scene.frame)
    assert result.ok, result.reason
    k = scene.frame.intrinsics
    s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
    assert s.path_rms_mm <= 5.0 and s.coverage >= 0.5, s

    scan = render_scan("lap", seed=1004, views=5, voxel=0.002, crop=0.4)
    result = extractor(Frame(points=scan.points, frame_id="world"))
    assert result.ok and result.joint == "lap", result.reason
    s = score_seam(result.seam_points, result.path, scan.truth, 1.0, scan.truth.pixel_footprint_m)
    assert s.path_rms_mm <= 5.0 and s.coverage >= 0.8, s
