"""One joint has one gap: the weld path does not hook off the joint where the halves' outlines
diverge.

On this tight wavy cut (3 mm gap) of a cylinder seen by a Kinect v2, near both silhouettes of the
cylinder the two halves' outlines run side by side 25 mm apart. Paired across that, their
centres continued the weld path 30 mm past each end of the joint, up to 17 mm off it (path
RMS 7.8 mm at confidence 0.85). The scene was a held-out one (seed 730009) and is a
development scene since.
"""

from __future__ import annotations

import numpy as np

from helpers import extract_scene


def _distance_to_truth(path: np.ndarray, truth) -> np.ndarray:
    line = np.concatenate([np.asarray(s.centerline) for s in truth.seams])
    return np.sqrt(((path[:, None, :] - line[None, :, :]) ** 2).sum(-1)).min(axis=1)


def test_the_weld_path_stays_on_a_tight_wavy_joint():
    scene, result, s = extract_scene("tight_curved", 730009, "kinect_v2")
    assert result.ok, result.reason
    off = _distance_to_truth(np.asarray(result.path), scene.truth)
    assert off.max() <= 0.010, off.max()   # (17 mm before; the last 10-20 mm of one end stay 5-9 mm off)
    assert s.path_rms_mm <= 3.0, s
