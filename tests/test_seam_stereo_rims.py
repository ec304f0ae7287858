"""Wide gaps seen by a stereo camera (issue 13): the rims the OAK-D's disparity noise and median
filter blur are still found and placed, and a refused frame says why each route refused.

The scenes are development seeds (740000-), not the held-out 730000- set the README reports."""

from __future__ import annotations

import numpy as np

from weldseam.seam import SeamExtractor, SeamParams, score_seam
from weldseam.seam._interface import RimCandidates, drop_fill


def _run(family: str, seed: int, camera: str):
    from weldseam.sim import render_scene

    scene = render_scene(family, seed=seed, camera=camera, profile="wide")
    result = SeamExtractor()(scene.frame)
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    rms = score_seam(result.seam_points, result.path, scene.truth, focal).path_rms_mm if result.ok else None
    return result, rms


def test_a_wide_butt_gap_through_stereo_noise_is_found_within_3_mm():
    # Two curved plates 15 mm apart, 1 m from the OAK-D (disparity steps of 4 mm there): main's
    # pipeline kept only the rim points the noise had pushed towards the other plate (the band
    # was one pixel wide, the noise wider), paired too few of them across the gap and refused the
    # seam (confidence 0.37: expected_error 0.42, density 0.50), reporting only the contact
    # route's doubt. Now 2.2 mm RMS at confidence 0.41, from the noise-wide band.
    result, rms = _run(*SCENE_FOUND)
    assert result.ok, result.reason
    assert rms <= 3.0, f"path RMS {rms:.1f} mm"
    assert result.debug["band"] > 0.004, "not the noise-wide band's seam"


def test_a_stereo_rim_blended_into_the_gap_does_not_pull_the_path_off():
    # Main's pipeline welded these gaps 5.1 and 5.9 mm off (confidence 0.94 and 0.98): its rim
    # points were pixels the median filter had blended with the table seen through the gap,
    # deeper than the plates' surfaces; without them, and with the rims on their surfaces, the
    # paths are on the joints (2.3 and 2.7 mm RMS).
    for scene in SCENES_NEAR_MISS:
        result, rms = _run(*scene)
        assert result.ok, (scene, result.reason)
        assert rms <= 3.0, f"{scene}: path RMS {rms:.1f} mm"


def test_a_time_of_flight_gap_with_sharp_rims_keeps_the_footprint_band():
    # The Kinect v2 sees these plates' rims sharp, but its depth noise at range made the
    # noise-wide band (alone, as the branch merged it) take in rows behind the rims: the seam was
    # refused (confidence 0.27, expected_error 0.27). Where the noise-wide band's seam is unsure,
    # the footprint band is tried: here its seam, 1.2 mm RMS.
    scene = ("plates_straight", 740001, "kinect_v2")
    result, rms = _run(*scene)
    assert result.ok, result.reason
    assert rms <= 2.0, f"path RMS {rms:.1f} mm"
    footprint_band = result.debug["band"]
    assert footprint_band <= 0.004, f"band {footprint_band * 1000:.1f} mm: not the footprint's"


def test_both_routes_refusals_are_named():
    # No two parts face each other here (the gap is filled at this range): the reason says so
    # before the contact route's doubt, instead of the contact route's doubt alone.
    result, _ = _run(*SCENE_REFUSED)
    assert result.status == "no_seam"
    assert result.reason.startswith("gap route: ") and "; contact route: " in result.reason, result.reason


# Development scenes (seed, camera), chosen on the development seeds.
SCENE_FOUND = ("plates_curved", 740008, "oak_d")
SCENES_NEAR_MISS = (("plates_straight", 740006, "oak_d"), ("plates_curved", 740012, "oak_d"))
SCENE_REFUSED = ("plates_straight", 740000, "oak_d")


def _plane_frame(h: int = 40, w: int = 60, z0: float = 1.0, f: float = 400.0):
    """An organized tilted plane (z grows with the row), camera (f, f, w/2, h/2)."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = z0 + 0.002 * (v - h / 2)
    x, y = (u - w / 2) * z / f, (v - h / 2) * z / f
    return np.stack([x, y, z], -1), (f, f, w / 2, h / 2)


def test_drop_fill_removes_blended_pixels_and_puts_the_rim_on_its_surface():
    points, camera = _plane_frame()
    h, w = points.shape[:2]
    own = np.zeros((h, w), dtype=bool)
    own[:, :30] = True  # the half: columns 0-29; the other half lies towards +x
    rim_col, fill_col = 29, 31
    rows = np.arange(10, 30)
    # The rim pixels: on the plane, with 1 mm of noise deeper; the fill pixels (two columns into
    # the gap, counted as the half's by the segmentation): 15 mm behind the plane.
    pts = points.copy()
    pts[rows, rim_col, 2] += 0.001
    pts[rows, fill_col, 2] += 0.015
    own[rows, fill_col] = True
    own[rows, 30] = False
    pix = np.concatenate([rows * w + rim_col, rows * w + fill_col])
    p = pts.reshape(-1, 3)[pix].astype(np.float32)
    across = np.tile([1.0, 0.0, 0.0], (len(pix), 1))
    cand = RimCandidates(points=p, pixels=pix, normals=np.full((len(pix), 3), np.nan), across=across,
                         distance=np.full(len(pix), 0.01))
    noise_k = 0.001  # sigma 1 mm at 1 m
    out = drop_fill(cand, pts, own, camera, noise_k, SeamParams().interface.fill_sigma,
                    SeamParams().interface.fill_reach)
    assert set(out.pixels.tolist()) == set((rows * w + rim_col).tolist())
    # Back on the plane, along their rays (the pixel stays where it is).
    truth = points.reshape(-1, 3)[out.pixels]
    assert np.abs(out.points[:, 2] - truth[:, 2]).max() < 2e-4
    ray_in = p[: len(rows)] / np.linalg.norm(p[: len(rows)], axis=1, keepdims=True)
    ray_out = out.points / np.linalg.norm(out.points, axis=1, keepdims=True)
    assert np.abs(ray_in - ray_out).max() < 1e-6
    # Off: the candidates as they were.
    same = drop_fill(cand, pts, own, camera, noise_k, 0.0, 6)
    assert same is cand
