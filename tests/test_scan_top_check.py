"""A side view's gap seam against the same workpiece seen from above.

A merged scan is seen from straight above and from 45 degrees either side. A gap, seen from any
side, breaks the surface across it in the view from above too (seen through, or one rim hidden
under the other: a step); where the view from above saw the surface run on unbroken, the side
view's "gap" is not one. These tests build the views with the scan route's own steps and ask
the check about a path along the true joint and about one drawn across an unbroken plate.
"""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.cloud import Frame
from weldseam.seam import SeamExtractor
from weldseam.seam import _scan_view as sv
from weldseam.seam.metrics import polyline_distance
from weldseam.seam.params import SeamParams
from weldseam.sim import render_scan

EVAL_SCAN = dict(views=5, voxel=0.002, crop=0.4)  # the recipe of `weldseam eval --input scan`


@pytest.fixture(scope="module")
def plates_from_above():
    scan = render_scan("plates_straight", seed=1003, **EVAL_SCAN)
    params = SeamParams()
    plane = sv.find_support_plane(scan.points, None, params.table.max_object_height, "cpu")
    e1, e2 = sv._plane_basis(plane.normal)
    hab = scan.points @ np.stack([plane.normal, e1, e2], axis=1)
    h, ab = hab[:, 0] + plane.d, np.ascontiguousarray(hab[:, 1:])
    cand = sv.find_candidates(ab, h, params.table.max_object_height, params.interface.max_gap,
                              max(3.0 * plane.sigma, 0.002), "cpu")[0]
    crop = sv.crop_points(plane, cand, ab, h, params.table.max_object_height)
    top = sv.support_view(scan.points, plane, cand, crop, e1, e2, 0.0, device="cpu")
    return scan, plane, top


def test_the_view_from_above_sees_a_true_gap_broken(plates_from_above):
    scan, plane, top = plates_from_above
    seam = scan.truth.seams[0]
    seen, contradicted = sv.contradicted_share(seam.centerline[seam.visible], seam.gap_m, top, plane.sigma)
    assert seen > 0.8
    assert contradicted < 0.1 * seen


def test_a_gap_drawn_across_an_unbroken_plate_is_contradicted(plates_from_above):
    scan, plane, top = plates_from_above
    seam = scan.truth.seams[0]
    line = seam.centerline[seam.visible]
    # Parallel to the joint, 40 mm onto one plate (both plates are 80-150 mm wide), keeping the
    # middle of it where the plate surely is.
    across = np.cross(plane.normal, line[-1] - line[0])
    across /= np.linalg.norm(across)
    shifted = line[len(line) // 4: 3 * len(line) // 4] + 0.04 * across
    seen, contradicted = sv.contradicted_share(shifted, seam.gap_m, top, plane.sigma)
    assert seen > 0.8
    assert contradicted > 0.8 * seen


def test_a_t_joint_scan_gets_no_side_view_butt_far_off_the_joint():
    # Scan seed 1017 of the T joint: a side view gave a 41 mm "butt" seam 219 mm from both
    # fillets at confidence 0.95, where the view from above saw the surface unbroken.
    scan = render_scan("fillet", seed=1017, **EVAL_SCAN)
    result = SeamExtractor(device="cpu")(Frame(points=scan.points, frame_id="world"))
    if result.ok:
        d = np.min([polyline_distance(result.path, s.centerline) for s in scan.truth.seams], axis=0)
        assert float(np.sqrt(np.mean(d ** 2))) < 0.005
    else:
        assert result.reason
