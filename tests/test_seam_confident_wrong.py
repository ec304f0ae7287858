"""Never a confident wrong seam: scenes of the ``wide`` profile that once gave a seam somewhere
else with confidence now say ``no_seam`` (issue 13), and the confidence falls with the depth
error the frame itself says to expect.

The scenes are development seeds (810000-, 740000-), not the held-out 730000- set the README reports."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from weldseam.seam import SeamExtractor, SeamParams, score_seam
from weldseam.seam import pipeline as seam_pipeline
from weldseam.seam._contact import corner_offset


def _run(family: str, seed: int, camera: str, params: SeamParams | None = None):
    from weldseam.sim import render_scene

    scene = render_scene(family, seed=seed, camera=camera, profile="wide")
    result = SeamExtractor(params)(scene.frame)
    focal = 0.5 * (scene.frame.intrinsics.fx + scene.frame.intrinsics.fy)
    rms = score_seam(result.seam_points, result.path, scene.truth, focal).path_rms_mm if result.ok else None
    return scene, result, rms


def test_a_row_of_dropouts_on_dark_clutter_is_no_seam():
    # Main's pipeline welded a sphere of clutter here: two patches of valid ToF depth split by
    # a row of invalid pixels on one dark ball, 415 mm from the plates' joint (confidence 0.43).
    # The pixels beside the "rims" fall off the patches as often as the midpoints see past them.
    _, result, rms = _run("tight_plates", 810000, "kinect_v2")
    assert not (result.ok and rms > 5.0), f"confident wrong seam, path RMS {rms:.0f} mm"
    assert result.status == "no_seam" and "contrast" in result.reason, result.reason
    assert result.debug["evidence"]["contrast"] < SeamParams().confidence.min_contrast


def test_two_clutter_objects_facing_each_other_are_no_joint():
    # A ball and a box beside a workpiece whose tight gap the OAK-D cannot see, 29 mm apart:
    # their outlines face each other along 21 mm, and the seam there was reported 323 mm from the
    # workpiece's with confidence 0.82. Parts 60-80 mm across joined along 21 mm are no joint.
    _, result, rms = _run("tight_curved", 740008, "oak_d")
    assert not (result.ok and rms > 5.0), f"confident wrong seam, path RMS {rms:.0f} mm"
    evidence = result.debug.get("evidence") or {}
    if not result.ok and evidence:
        assert evidence["span"] < 0.4, evidence


def test_a_joint_spans_its_parts():
    # The span term: the seam's length over the smaller half's size (f sqrt(pixels)); no
    # evidence at 0.4, full at 0.7, and it multiplies the confidence.
    from weldseam.seam._confidence import Evidence

    base = dict(supported=1.0, gap_spread=0.0, crossing=0.0, open=1.0, inliers=1.0, density=1.0, share=1.0,
                contrast=1.0, expected_error=0.0)
    assert Evidence(**base, span=1.2).confidence() == pytest.approx(1.0)
    assert Evidence(**base, span=0.55).confidence() == pytest.approx(0.5)
    assert Evidence(**base, span=0.3).confidence() == 0.0


def test_a_bridged_wide_gap_is_no_fillet():
    # The OAK-D's median filter bridges the inclined cut's gap between the near half's rim and
    # the far half's cut face: the normals bend by 88 degrees across the fill, and main's pipeline
    # reported a fillet 16.5 mm off the seam with confidence 1.0. The side planes do not meet there.
    _, result, rms = _run("paper_inclined", 810000, "oak_d")
    assert not (result.ok and rms > 5.0), f"confident wrong seam, path RMS {rms:.1f} mm"
    if not result.ok:
        assert result.reason


def test_a_step_beside_the_line_only_is_no_lap():
    # Main's pipeline welded 7.3 mm off this lap's seam with confidence 0.71 (Kinect v2): a line
    # with a 4.3 mm step 2-8 px from it but none 8-16 px out (0.9 mm). A lap's step lies between
    # two plates and holds in both bands.
    _, result, rms = _run("lap", 740005, "kinect_v2")
    assert not (result.ok and rms > 5.0), f"confident wrong seam, path RMS {rms:.1f} mm"


@pytest.mark.parametrize("family,seed", [("paper_straight", 102), ("plates_straight", 103)])
def test_a_crease_beside_a_gap_seen_clearly_is_no_fillet(family, seed):
    # The OAK-D sees these halves face each other across the gap (the gap route's evidence is
    # sure of the joint, not of its placement), and the contact route found a crease beside it:
    # main's pipeline reported a fillet 17 mm (cylinder, confidence 0.99) and 4.6 mm (plates,
    # 0.62, path RMS 6.4 mm) from the refused seam. A touching joint's line stands for a gap
    # seen open only where it runs down its middle.
    _, result, rms = _run(family, seed, "oak_d")
    assert not (result.ok and rms > 5.0), f"confident wrong seam, path RMS {rms:.1f} mm"
    if not result.ok:
        # Refused as a gap seen but not placed (where the crease beside it is no fillet either,
        # the contact route's own refusal follows: "gap route: unsure ...; contact route: ...").
        assert result.reason.removeprefix("gap route: ").startswith("unsure"), result.reason


def test_the_confidence_falls_with_the_frames_depth_noise_and_the_tolerance(monkeypatch):
    from weldseam.sim import render_scene

    frame = render_scene("plates_straight", seed=0).frame
    lenient = replace(SeamParams(), confidence=replace(SeamParams().confidence, min_confidence=0.0))
    found = SeamExtractor(lenient)(frame)
    assert found.ok, found.reason
    base_error = found.debug["evidence"]["expected_error"]
    assert 0.0 < base_error < 1.0  # the Kinect v2 can place this path within the 5 mm tolerance

    # The frame's own noise estimate (the support plane's residual) scales the expected error.
    real_find_support = seam_pipeline.find_support

    def noisier(factor):
        def find_support(*args, **kw):
            s = real_find_support(*args, **kw)
            return replace(s, noise_k=s.noise_k * factor) if s is not None else s
        return find_support

    errors, confidences = [], []
    for factor in (1.0, 3.0, 6.0):
        monkeypatch.setattr(seam_pipeline, "find_support", noisier(factor))
        r = SeamExtractor(lenient)(frame)
        errors.append(r.debug["evidence"]["expected_error"])
        confidences.append(r.confidence)
    monkeypatch.setattr(seam_pipeline, "find_support", real_find_support)
    assert errors[0] < errors[1] < errors[2]
    assert confidences[2] < confidences[0]

    # A weld tolerance tighter than the path error to expect refuses the seam, and says why.
    tolerance = 0.9 * base_error * SeamParams().confidence.path_tolerance
    strict = replace(SeamParams(), confidence=replace(SeamParams().confidence, path_tolerance=tolerance))
    refused = SeamExtractor(strict)(frame)
    assert refused.status == "no_seam" and "expected_error" in refused.reason, refused.reason


def test_corner_offset_is_the_distance_from_where_the_side_planes_meet():
    # Planes z = 0 (normal +z) and x = 0 (normal +x) meet along the y axis.
    planes = ((np.zeros(3), np.array([0.0, 0.0, 1.0])), (np.zeros(3), np.array([1.0, 0.0, 0.0])))
    on = np.stack([np.zeros(20), np.linspace(-0.05, 0.05, 20), np.zeros(20)], axis=1)
    assert corner_offset(on, planes) == pytest.approx(0.0, abs=1e-12)
    assert corner_offset(on + [0.003, 0.0, 0.004], planes) == pytest.approx(0.005)
    parallel = (planes[0], (np.array([0.0, 0.0, 0.01]), np.array([0.0, 0.0, 1.0])))
    assert corner_offset(on, parallel) == float("inf")
