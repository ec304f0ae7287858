"""Two halves joined by a narrow bridge across their gap are still two halves; two plates one over
the other (a lap) are not halves of a gap.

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


def test_a_lap_split_at_its_hidden_strip_is_no_butt_gap():
    # The upper plate hides a strip of the lower one beside its edge; shrunk by a pixel, the mask
    # fell apart there, and the strip was taken for a 8 mm butt gap: the path ran down its middle,
    # 9 mm RMS from the lap's weld at confidence 0.93 (a fresh scene, seed 760001).
    _, result, s = extract_scene("lap", 760001, "kinect_v2")
    assert not (result.ok and result.joint == "butt"), (result.joint, s)
