"""Two halves joined by a narrow bridge across their gap are still two halves; two plates one over
the other (a lap) are not halves of a gap.

A stereo camera's matcher and median filter close a gap for a few rows where it narrows (a
tack weld does the same): a bridge a pixel or two wide, and the object mask's components are
one. On the simulated OAK-D scene below (plates 1.1 m away, the gap 3-4 pixels wide) the seam
was "no two parts face each other". Where the filter closes a narrower gap every few rows, the
bridges are longer, and only the depth jumps (not the creases the stereo noise marks everywhere)
may bound the shrunk mask.
"""

from __future__ import annotations

from helpers import extract_scene


def test_plates_whose_gap_a_stereo_filter_bridged_get_their_seam():
    _, result, s = extract_scene("plates_straight", 740019, "oak_d")
    assert result.ok, result.reason
    assert s.recall >= 0.8 and s.path_rms_mm <= 3.0, s


def test_a_gap_the_filter_closed_every_few_rows_still_divides_the_halves():
    # A tight gap on the OAK-D, 1-2 px wide: the median filter closes it over stretches of 3-6 rows,
    # longer than one pixel of shrinking cuts, and the stereo noise marks creases all over the plates,
    # so that shrinking the crease-free mask shattered them. The seam was "no two parts face each other".
    _, result, s = extract_scene("tight_plates", 103, "oak_d", "classic")
    assert result.ok, result.reason
    assert s.recall >= 0.85 and s.path_rms_mm <= 1.5, s


def test_curved_plates_split_at_their_gap_are_no_flush_groove():
    # Where no split was found the plates were one object, and a groove on it made a confident
    # "seam" 56 mm from the joint. Split at the gap, their seam is judged as a gap's, and refused
    # there (the stereo noise leaves it unsure), or placed on the joint.
    _, result, s = extract_scene("plates_curved", 101, "oak_d", "wide")
    assert not result.ok or s.path_rms_mm <= 5.0, (result.confidence, s)


def test_a_lap_split_at_its_hidden_strip_is_no_butt_gap():
    # The upper plate hides a strip of the lower one beside its edge; shrunk by a pixel, the mask
    # fell apart there, and the strip was taken for a 8 mm butt gap: the path ran down its middle,
    # 9 mm RMS from the lap's weld at confidence 0.93 (a fresh scene, seed 760001).
    _, result, s = extract_scene("lap", 760001, "kinect_v2")
    assert not (result.ok and result.joint == "butt"), (result.joint, s)
