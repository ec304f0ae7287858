"""A crease is continuous; a line along which the depth jumps all the way is an occluding rim.

An inclined cut's near half can hide the gap and show, past its rim, the far half's cut face at
nearly a right angle to its own surface: the two faces, their planes meeting within three pixels
of the rim, read as a T joint's crease (a fresh OAK-D paper_inclined scene: a "fillet" 17 mm off
the gap's centre line at confidence 0.999). But the faces of a crease meet; across an occluding
rim the depth jumps, and it does so along the whole line. A foot of a web seen at a slant lies
beside the web's occluding edge too, and is judged by its own key.
"""

from __future__ import annotations

from helpers import extract_scene
from weldseam.seam._confidence import contact_confidence

# The terms the contact search measured on that scene's line (rounded), and a crease's.
RIM = {"side_angle": 86.4, "side_angle_far": 31.2, "plane_angle_far": 32.5, "step_m": 0.009,
       "step_far_m": 0.013, "lap_step_m": 0.015, "lap_step_far_m": 0.013, "marked": 1.0,
       "marks_per_pixel": 1.41, "balance": 0.35, "residual_px": 0.70, "spread_px": 0.70,
       "expected_error": 0.5, "corner_px": 2.83, "groove_sigma": 21.1, "jump_fraction": 1.0}


def test_a_crease_along_a_depth_jump_all_the_way_is_no_fillet():
    confidence, scores, joint = contact_confidence(RIM)
    assert scores["continuous"] == 0.0 and confidence < 0.4
    # The same line with the depth continuous along most of it is a sure fillet.
    confidence, scores, joint = contact_confidence(RIM | {"jump_fraction": 0.5})
    assert joint == "fillet" and confidence > 0.9


def test_the_occluding_rim_of_an_inclined_cut_is_not_welded_as_a_fillet():
    scene, result, score = extract_scene("paper_inclined", 750003, "oak_d")
    assert not (result.ok and result.joint == "fillet"), (result.joint, score)


def test_a_web_s_foot_beside_its_occluding_edge_is_still_a_fillet():
    # The foot of a web seen at a slant: the path lies beside a depth jump on 97 % of its length.
    scene, result, score = extract_scene("fillet", 730017, "oak_d")
    assert result.ok and result.joint == "fillet", result.reason
    assert score.precision >= 0.9 and score.path_rms_mm <= 1.5
