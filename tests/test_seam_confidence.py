"""Confidence and refusal: real clouds without a joint give no seam; a stricter minimum refuses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from weldseam.cloud import read_cloud
from weldseam.seam import SeamExtractor, SeamParams
from weldseam.seam.pipeline import SeamResult


@pytest.fixture(scope="module")
def extractor():
    return SeamExtractor(device="cpu")


def test_no_real_kinect_cloud_gets_a_seam(extractor, kinect_clouds):
    # People, an office, a mug and a milk carton on tables: no weld joint anywhere.
    assert len(kinect_clouds) == 7
    seams = {}
    for path in kinect_clouds:
        result = extractor(read_cloud(path))
        out = result.to_json()
        assert 0.0 <= out["confidence"] <= 1.0
        if result.ok:
            seams[path.name] = (round(result.length_m * 1000), round(result.confidence, 2))
        else:
            assert out["reason"] and out["path"] == []
    assert not seams, f"seams found where there is no joint: {seams}"


def test_confidence_is_reported_and_a_stricter_minimum_refuses():
    from weldseam.sim import render_scene

    frame = render_scene("plates_straight", seed=0).frame
    lenient = SeamParams()
    # One rim band only: with the noise-wide band first, a stricter minimum would try the
    # footprint band's seam next (its own confidence), which is not what this test is about.
    lenient = replace(lenient, confidence=replace(lenient.confidence, min_confidence=0.0),
                      interface=replace(lenient.interface, noise_slack=0.0))
    found = SeamExtractor(lenient)(frame)
    assert found.ok, found.reason
    out = found.to_json()
    assert 0.0 < out["confidence"] <= 1.0
    # Just above the seam's own confidence: the same frame is refused, and says why.
    strict = replace(lenient, confidence=replace(lenient.confidence, min_confidence=float(
        np.nextafter(found.confidence, 2.0))))
    refused = SeamExtractor(strict)(frame)
    assert refused.status == "no_seam" and "confidence" in refused.reason
    refused_out = refused.to_json()
    assert set(out) <= set(refused_out) | {"reason"} and refused_out["path"] == []
    assert refused_out["confidence"] == pytest.approx(out["confidence"], abs=1e-4)
    # The seam topic carries it too, for the robot node's own min_confidence.
    from weldseam.nodes.seam import result_to_message

    assert result_to_message(found).meta["confidence"] == pytest.approx(found.confidence)
