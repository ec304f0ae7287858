"""Wide gaps seen by a stereo camera (issue 13): a refused frame says why each route refused.

The scenes are development seeds (740000-), not the held-out 730000- set the README reports."""

from __future__ import annotations

import numpy as np

from weldseam.seam import SeamExtractor, score_seam


def _run(family: str, seed: int, camera: str):
    from weldseam.sim import render_scene

    scene = render_scene(family, seed=seed, camera=camera, profile="wide")
    result = SeamExtractor()(scene.frame)
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    rms = score_seam(result.seam_points, result.path, scene.truth, focal).path_rms_mm if result.ok else None
    return result, rms


def test_both_routes_refusals_are_named():
    # No two parts face each other here (the gap is filled at this range): the reason says so
    # before the contact route's doubt, instead of the contact route's doubt alone.
    result, _ = _run(*SCENE_REFUSED)
    assert result.status == "no_seam"
    assert result.reason.startswith("gap route: ") and "; contact route: " in result.reason, result.reason


# Development scenes (seed, camera), chosen on the development seeds.
SCENE_REFUSED = ("plates_straight", 740000, "oak_d")
