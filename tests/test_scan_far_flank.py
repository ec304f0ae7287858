"""The far flank of a loop seam in a merged scan: a side view that sees the same joint where the
chosen view does not.

A standing cone's cut runs all round it; seen from above it is hidden under the upper part, and
each 45-degree side view sees the near half of the ring. The two side views' paths need not meet,
so the other view's seam points were left out and recall stopped near a half. A side view whose
seam is a gap of the chosen one's kind and width is the same joint: its points hidden from the
chosen view are added (the path stays the chosen view's).
"""

from __future__ import annotations

from weldseam.cloud import Frame
from weldseam.seam import SeamExtractor, score_seam
from weldseam.sim import render_scan


def test_a_cones_cut_seen_by_both_side_views_is_found_round_both_flanks():
    scan = render_scan("cone", seed=1000, views=5, voxel=0.002, crop=0.4)  # the eval's scan recipe
    result = SeamExtractor(device="cpu")(Frame(points=scan.points, frame_id="world"))
    assert result.ok, result.reason
    s = score_seam(result.seam_points, result.path, scan.truth, 1.0, scan.truth.pixel_footprint_m)
    # Before: recall 0.70 from the view from above and one side view; the other side view's half
    # of the ring (its path apart from the chosen one's) was not taken.
    assert s.recall >= 0.85 and s.precision >= 0.9, s
    assert {45.0, -45.0} <= set(result.to_json()["view"]["views_fused"])
