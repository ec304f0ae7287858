"""The torch directions a robot follows: the joint's surface normal (butt) or the bisector of its faces (fillet, lap)."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.seam import SeamExtractor
from weldseam.sim import render_scene


def _median_angle_deg(result, truth) -> float:
    """Median over the path of the angle between the torch direction and the true one at the
    nearest true centre-line sample (written out here: no code shared with the pipeline)."""
    centre = np.concatenate([np.asarray(s.centerline, float) for s in truth.seams])
    true_dir = np.concatenate([np.asarray(s.torch_dir, float) for s in truth.seams])
    path, torch = np.asarray(result.path, float), np.asarray(result.torch_dir, float)
    nearest = np.argmin(((path[:, None, :] - centre[None, :, :]) ** 2).sum(-1), axis=1)
    cos = (torch * true_dir[nearest]).sum(1) / (np.linalg.norm(torch, axis=1) * np.linalg.norm(true_dir[nearest], axis=1))
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1.0, 1.0)))))


@pytest.fixture(scope="module")
def extractor():
    return SeamExtractor(device="cpu")


@pytest.mark.parametrize("family", ["paper_straight", "plates_straight", "fillet"])
def test_the_torch_points_out_of_the_joint_within_a_few_degrees(extractor, family):
    # The rims' own normals lean 20-45 deg off (their windows straddle the gap's edge or the
    # crease); the surfaces beside the joint give the direction.
    scene = render_scene(family, seed=100, camera="kinect_v2")
    result = extractor(scene.frame)
    assert result.ok
    assert len(result.torch_dir) == len(result.path)
    assert np.allclose(np.linalg.norm(result.torch_dir, axis=1), 1.0, atol=1e-6)
    assert _median_angle_deg(result, scene.truth) < 12.0
