"""A tight gap is seen only by the pixels inside it, which the object mask leaves out.

Two thin plates lie on a table, 2.5 mm apart (about 1.3 pixels at 0.7 m on a Kinect v2). The
rays that fall into the gap reach the table under it, or the far plate's cut face a few
millimetres down: at the table's height they are not "objects", and without them the groove
the joint leaves is invisible. The scene is ray-cast here (boxes and a plane), not by the
simulator.
"""

from __future__ import annotations

import numpy as np
import pytest

from raycast import hit_box, look_at_origin

from weldseam.cloud import CameraIntrinsics, Frame
from weldseam.seam import SeamExtractor
from weldseam.seam._groove import with_gap_pixels

W, H, F = 512, 424, 365.0       # a Kinect v2
GAP, THICK = 0.0025, 0.004      # m
PLATE = (0.09, 0.07)            # m, each plate's extent across and along the seam (x, y)


def _tight_butt_frame(seed):
    rot, eye = look_at_origin(0.7, 55.0, -110.0)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays_cam = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u)], axis=-1).reshape(-1, 3)
    dirs = rays_cam @ rot.T
    g = GAP / 2
    ts = np.stack([
        hit_box(eye, dirs, (-0.5, -0.4, -0.03), (0.5, 0.4, 0.0)),                      # table top
        hit_box(eye, dirs, (-PLATE[0] - g, -PLATE[1] / 2, 0.0), (-g, PLATE[1] / 2, THICK)),
        hit_box(eye, dirs, (g, -PLATE[1] / 2, 0.0), (PLATE[0] + g, PLATE[1] / 2, THICK)),
    ], axis=1)
    t = ts.min(axis=1)
    hit = np.isfinite(t)
    z_cam = np.where(hit, t, 1.0) * rays_cam[:, 2]
    rng = np.random.default_rng(seed)
    z_cam = z_cam + rng.normal(0.0, 0.0012 * z_cam ** 2)   # time-of-flight-like, sigma = k z^2
    points = (rays_cam * z_cam[:, None]).reshape(H, W, 3).astype(np.float32)
    points[~hit.reshape(H, W)] = np.nan
    return Frame(points=points, intrinsics=CameraIntrinsics(W, H, F, F, W / 2, H / 2)), rot, eye


def test_pixels_deeper_than_the_object_either_side_join_it_and_others_do_not():
    h, w = 30, 60
    z = np.full((h, w), 1.0)
    obj = np.zeros((h, w), bool)
    obj[5:25, 5:55] = True
    obj[5:25, 40] = False                    # a mixed pixel behind an occluding edge: between
    z[:, :40] = 0.95                         # the near surface (left) and the far one (right)
    z[5:25, 40] = 0.97
    obj[5:25, 20] = False
    z[5:25, 20] = 0.954                      # a one-pixel slit seeing into a gap
    z[12, 20] = np.nan                       # one slit pixel measured nothing
    points = np.zeros((h, w, 3), np.float32)
    points[..., 2] = z
    out = with_gap_pixels(obj, points)
    assert out[5:25, 20].sum() == 19 and not out[12, 20]
    assert not out[5:25, 40].any()
    assert out[obj].all()
    assert not out[:5].any() and not out[25:].any() and not out[:, :5].any() and not out[:, 55:].any()


@pytest.mark.parametrize("seed", [0, 1])
def test_a_tight_butt_gap_between_thin_plates_is_found_as_a_groove(seed):
    frame, rot, eye = _tight_butt_frame(seed)
    result = SeamExtractor(device="cpu")(frame)
    assert result.ok, result.reason
    world = result.path @ rot.T + eye
    # The seam: the line x = 0 on the plates' top face, along y.
    assert np.median(np.abs(world[:, 0])) < 0.003, world
    assert np.median(np.abs(world[:, 2] - THICK)) < 0.004, world
    span = world[:, 1].max() - world[:, 1].min()
    assert span > 0.6 * PLATE[1], span
