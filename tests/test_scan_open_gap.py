"""What counts as a gap seen open in a merged scan's virtual view, and the confident wrong seams
that the old test let through.

A midpoint pixel between two paired rims "sees past the surface" when it is deeper than their
centre. In a merged scan's virtual view it must also lie lower over the support plane than both
rims: a lap's step (the top plate's edge over the lower plate) puts it on the lower plate, deeper
than the centre but at the lower rim's height.
"""

from __future__ import annotations

import numpy as np

from weldseam.cloud import Frame
from weldseam.seam import SeamExtractor, score_seam
from weldseam.seam._confidence import _open_pairs

SIGMA_K = 0.001          # sigma = k z^2: 1 mm at 1 m
TABLE = np.array([0.0, 0.0, -1.0, 1.010])  # camera looking straight down at a table 1.010 m away


def _row(*pixels: tuple[float, float]) -> np.ndarray:
    """A 1 x 3 organized cloud: rim A, the pixel between, rim B, each given as (x, z) in metres."""
    pts = np.full((1, 3, 3), np.nan, dtype=np.float32)
    for k, (x, z) in enumerate(pixels):
        pts[0, k] = (x, 0.0, z)
    return pts


def _is_open(points: np.ndarray, plane: np.ndarray | None) -> bool:
    valid = np.isfinite(points[..., 2])
    centre = 0.5 * (points[0, 0] + points[0, 2]).astype(np.float64)
    return bool(_open_pairs(points, valid, np.array([0]), np.array([2]), centre[None], SIGMA_K,
                            merged_plane=plane)[0])


def test_a_gap_showing_the_table_below_both_rims_is_open_in_either_view():
    # Two 10 mm plates, their tops 1.000 m away, the table between the rims.
    gap = _row((-0.006, 1.000), (0.0, 1.010), (0.006, 1.000))
    assert _is_open(gap, None)
    assert _is_open(gap, TABLE)


def test_a_lap_step_seen_from_above_is_not_a_gap_in_a_merged_view():
    # The upper rim 8 mm above the lower one, the pixel between on the lower plate: 4.5 mm
    # (4.5 sigma) deeper than the pair's centre, but no lower over the table than the lower rim.
    step = _row((-0.003, 0.992), (0.0, 1.0005), (0.003, 1.000))
    assert _is_open(step, None)          # what the depth test alone says
    assert not _is_open(step, TABLE)


def test_merged_lap_scans_get_no_confident_wrong_butt_seam():
    from weldseam.sim import render_scan

    # The eval's scan recipe (five views, 2 mm voxels, 0.4 m crop). These lap scans gave a
    # "butt" seam across the top plate's step, 6.5-9 mm off the joint at confidence 0.68-0.88;
    # a seam that is given must now lie on the joint, and a refusal says why.
    extractor = SeamExtractor(device="cpu")
    for seed in (1000, 1009):
        scan = render_scan("lap", seed=seed, views=5, voxel=0.002, crop=0.4)
        result = extractor(Frame(points=scan.points, frame_id="world"))
        if not result.ok:
            assert result.reason
            continue
        s = score_seam(result.seam_points, result.path, scan.truth, 1.0, scan.truth.pixel_footprint_m)
        assert s.path_rms_mm <= 5.0, (seed, result.joint, result.confidence, s)
