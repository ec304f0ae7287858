"""Flying pixels and depth jumps: the Warp stencils against their NumPy references."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.kernels._reference_depth_discontinuities import jumps_reference, surface_reference
from weldseam.kernels.depth_discontinuities import DepthDiscontinuities, DepthDiscontinuityParams

DEVICES = ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)]


def _step_scene():
    """A tilted plane with a raised box (a 5 cm step), noise, holes and mixed pixels."""
    from weldseam.cloud.frame import CameraIntrinsics, depth_to_points

    k = CameraIntrinsics(width=120, height=90, fx=400.0, fy=400.0, cx=59.5, cy=44.5)   # 2.5 mm pixels
    v, u = np.mgrid[0:90, 0:120]
    depth = 1.0 + 0.004 * (v - 45)                      # steep but smooth
    depth[30:60, 40:80] -= 0.05                          # the box: a jump all round
    rng = np.random.default_rng(0)
    depth += rng.normal(0, 0.0005, depth.shape)
    depth[30, 40:80] = 0.5 * (depth[29, 40:80] + depth[31, 40:80])   # mixed pixels halfway down the step
    depth[(rng.random(depth.shape) < 0.02) & (np.abs(v - 30) > 2)] = np.nan       # dropouts
    return depth_to_points(depth, k), k


@pytest.mark.parametrize("device,parallel", [("cpu", False), ("cpu", True),
                                             pytest.param("cuda:0", None, marks=pytest.mark.cuda)])
def test_stencils_match_the_references(device, parallel, kinect_clouds):
    pts, k = _step_scene()
    clouds = [(pts, k.fx)]
    from weldseam.cloud import read_cloud

    f = read_cloud(kinect_clouds[0])
    clouds.append((f.points, f.intrinsics.fx))
    for points, focal in clouds:
        valid = np.isfinite(points).all(-1)
        dd = DepthDiscontinuities(DepthDiscontinuityParams(focal=focal), device, _parallel=parallel)
        surface = dd.surface(points, valid)
        np.testing.assert_array_equal(surface, surface_reference(points, valid, focal))
        expected = jumps_reference(points, surface, focal)
        np.testing.assert_array_equal(dd.jumps(points, surface), expected)
        # Restricted to a window (the pipeline's crop to the objects): the same jumps inside it.
        window = np.zeros(valid.shape, dtype=bool)
        h, w = valid.shape
        window[h // 4: 3 * h // 4, w // 4: 3 * w // 4] = True
        grown = np.zeros_like(window)
        grown[h // 4 - 1: 3 * h // 4 + 1, w // 4 - 1: 3 * w // 4 + 1] = True
        inside = dd.jumps(points, surface, where=grown) & window
        np.testing.assert_array_equal(inside, expected & window)
        assert not dd.jumps(points, surface, where=np.zeros_like(window)).any()


def test_jumps_mark_the_step_not_the_slope():
    pts, k = _step_scene()
    valid = np.isfinite(pts).all(-1)
    dd = DepthDiscontinuities(DepthDiscontinuityParams(focal=k.fx), "cpu")
    surface = dd.surface(pts, valid)
    assert not surface[30, 45:75].any()                  # mixed pixels removed
    jumps = dd.jumps(pts, surface)
    # The box outline is marked along most of its length...
    assert jumps[58:62, 45:75].any(axis=0).mean() > 0.9
    # ... the steep smooth plane far from it is not.
    assert jumps[5:20, 5:30].mean() < 0.01
