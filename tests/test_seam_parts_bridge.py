"""Two halves joined by a narrow bridge across their gap are still two halves.

A stereo camera's matcher and median filter close a gap for a few rows where it narrows (a
tack weld does the same): a bridge a pixel or two wide, and the object mask's components are
one. On the simulated OAK-D scene below (plates 1.1 m away, the gap 3-4 pixels wide) the seam
was "no two parts face each other".
"""

from __future__ import annotations

from helpers import extract_scene


def test_plates_whose_gap_a_stereo_filter_bridged_get_their_seam():
    _, result, s = extract_scene("plates_straight", 740019, "oak_d")
    assert result.ok, result.reason
    assert s.recall >= 0.8 and s.path_rms_mm <= 3.0, s
