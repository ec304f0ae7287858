"""A tight gap's own pixels are mostly missing, and the holes they leave are the gap.

A time-of-flight pixel that straddles a 1-4 mm gap mixes the rims with what lies under them and
is dropped as a flying pixel; the pixels left along the gap are a dashed line between holes.
Groove marks are kept 2 px inside the object's outline (mixed pixels line a silhouette), and
shrinking the mask from those holes dropped the groove's marks beside them. A hole whose sides
lie in one surface is a slit of it (`flush_slits`); across a lap's step they lie a step apart.
The pipeline fills slits only where the contact line is not found without (a retry).
"""

from __future__ import annotations

import numpy as np

from helpers import extract_scene
from weldseam.seam._groove import flush_slits

H, W, F, Z = 60, 80, 365.0, 0.8      # a Kinect v2 patch 0.8 m away
MIN_STEP = 0.002                      # groove.min_step


def _plane_patch(step: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, normals, mask) of a plane facing the camera with a one-pixel column of missing
    pixels at u = 40; the right of it ``step`` m farther away."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    z = np.where(u > 40, Z + step, Z)
    pts = np.stack([(u - W / 2) / F * z, (v - H / 2) / F * z, z], -1).astype(np.float32)
    pts[:, 40] = np.nan
    normals = np.zeros_like(pts)
    normals[..., 2] = -1.0
    normals[:, 40] = np.nan
    return pts, normals, np.isfinite(pts[..., 2])


def test_a_missing_line_in_a_flush_surface_is_a_slit_of_it():
    pts, normals, mask = _plane_patch()
    slit = flush_slits(mask, pts, normals, MIN_STEP)
    assert slit[:, 40].all() and slit.sum() == H    # the column, and nothing else
    assert not (slit & mask).any()


def test_a_shadow_beside_a_step_is_not_a_slit():
    pts, normals, mask = _plane_patch(step=0.006)   # a 6 mm plate's edge
    assert not flush_slits(mask, pts, normals, MIN_STEP).any()


def test_a_step_below_the_lap_threshold_still_counts_as_flush():
    pts, normals, mask = _plane_patch(step=0.001)
    assert flush_slits(mask, pts, normals, MIN_STEP)[1:-1, 40].all()


def test_a_tight_butt_whose_gap_pixels_were_dropped_is_found():
    # 3.6 mm gap, 2.9 mm pixels: no_seam before ("no two parts face each other"; the contact route
    # unsure); found on the second look, with the slits counted in.
    scene, result, score = extract_scene("tight_plates", 730017, "kinect_v2")
    assert result.ok, result.reason
    assert result.joint == "butt"
    assert score.precision >= 0.95 and score.recall >= 0.75
    assert score.path_rms_mm <= 1.0


def test_a_lap_refused_beside_the_holes_along_its_step_is_found_with_them_counted_in():
    # The holes filled lie along the step's foot (along it, each has one plate on both sides); the
    # lap was refused as unsure before.
    scene, result, score = extract_scene("lap", 102, "kinect_v2")
    assert result.ok, result.reason
    assert result.joint == "lap"
    assert score.precision >= 0.95 and score.path_rms_mm <= 2.5
