"""Two halves joined by a narrow bridge across their gap are still two halves.

A stereo camera's matcher and median filter close a gap for a few rows where it narrows (a
tack weld does the same): a bridge a pixel or two wide, and the object mask's components are
one. On the simulated OAK-D scene below (plates 1.1 m away, the gap 3-4 pixels wide) the seam
was "no two parts face each other".
"""

from __future__ import annotations

from weldseam.seam import SeamExtractor, score_seam
from weldseam.sim import render_scene


def test_plates_whose_gap_a_stereo_filter_bridged_get_their_seam():
    scene = render_scene("plates_straight", seed=740019, camera="oak_d", profile="wide")
    result = SeamExtractor(device="cpu")(scene.frame)
    assert result.ok, result.reason
    k = scene.frame.intrinsics
    s = score_seam(result.seam_points, result.path, scene.truth, 0.5 * (k.fx + k.fy))
    assert s.recall >= 0.8 and s.path_rms_mm <= 3.0, s
