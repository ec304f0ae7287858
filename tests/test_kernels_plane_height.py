"""Heights above a support plane and their noise-sigma classes against plain NumPy."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.errors import InputError
from weldseam.kernels.plane_height import GROW, OVER, SEED, TABLE, PlaneHeight, PlaneHeightParams


def _scene(seed=0):
    """A table 1 m below the camera seen at an angle, a block on it, a wall beyond its edge."""
    rng = np.random.default_rng(seed)
    h, w = 90, 120
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    x = (u - 60) * 0.01
    y = (v - 45) * 0.01
    z = 1.0 + 0.3 * y + rng.normal(0, 0.001, (h, w))
    z[30:50, 40:70] -= 0.05                      # the block, 5 cm up (the camera looks down +z)
    z[:, 110:] -= 0.4                            # a wall beyond the table's far edge
    pts = np.stack([x, y, z], -1).astype(np.float32)
    pts[rng.random((h, w)) < 0.03] = np.nan
    valid = np.isfinite(pts).all(-1) & (rng.random((h, w)) > 0.02)
    n = np.array([0.0, -0.3, 1.0])
    n /= -np.linalg.norm(n)                      # towards the camera
    plane = np.array([*n, -n @ np.array([0.0, 0.0, 1.0])], np.float32)
    return pts, valid, plane


def _oracle(pts, valid, plane, k, prm, hull=None, e1=None, e2=None):
    p = pts.astype(np.float32)
    h = (p[..., 0] * plane[0] + p[..., 1] * plane[1] + p[..., 2] * plane[2] + plane[3]).astype(np.float32)
    ok = valid & np.isfinite(p).all(-1)
    sig = np.float32(k) * p[..., 2] * p[..., 2]
    flags = np.zeros(h.shape, np.uint8)
    with np.errstate(invalid="ignore"):
        flags[ok & (np.abs(h) <= np.maximum(prm.table_sigma * sig, prm.table_floor))] |= TABLE
        flags[ok & (h > np.maximum(prm.grow_sigma * sig, prm.min_height))] |= GROW
        flags[ok & (h > np.maximum(prm.seed_sigma * sig, 2 * prm.min_height))] |= SEED
        if hull is not None:
            q = np.stack([p @ e1, p @ e2], -1)
            inside = np.ones(h.shape, bool)
            for a, b in zip(hull, np.roll(hull, -1, axis=0)):
                inside &= (b[0] - a[0]) * (q[..., 1] - a[1]) - (b[1] - a[1]) * (q[..., 0] - a[0]) >= -prm.hull_slack
            flags[((flags & GROW) != 0) & inside & (h <= prm.max_height)] |= OVER
    return np.where(ok, h, np.nan), flags


@pytest.mark.parametrize("device,parallel", [("cpu", False), ("cpu", True),
                                             pytest.param("cuda:0", None, marks=pytest.mark.cuda)])
def test_classes_match_numpy(device, parallel):
    pts, valid, plane = _scene()
    prm = PlaneHeightParams()
    ph = PlaneHeight(prm, device, _parallel=parallel)
    height, flags = ph.classify(pts, valid, plane, 1e-3)
    h_ref, f_ref = _oracle(pts, valid, plane, 1e-3, prm)
    np.testing.assert_allclose(height, h_ref, atol=2e-6)
    assert (np.isnan(height) == np.isnan(h_ref)).all()
    assert (flags != f_ref).sum() <= 2        # float rounding at a threshold, at most
    # The block is an object with seeds; the table around it is table.
    block = valid[32:48, 42:68]
    assert (flags[32:48, 42:68][block] & SEED).all() and (flags[60:80, 10:30][valid[60:80, 10:30]] & TABLE).all()
    # An outline that stops before the wall: the wall grows but is not over the table.
    e1, e2 = np.array([1.0, 0, 0]), np.cross(plane[:3], [1.0, 0, 0])
    e2 /= np.linalg.norm(e2)
    hull = np.array([[-0.6, -0.6], [0.45, -0.6], [0.45, 0.6], [-0.6, 0.6]])   # counter-clockwise
    over = ph.over(hull, e1, e2)
    _, f_over = _oracle(pts, valid, plane, 1e-3, prm, hull, e1, e2)
    assert (over != f_over).sum() <= 2
    assert (over[32:48, 42:68][block] & OVER).all()
    assert not (over[:, 112:] & OVER).any() and (over[:, 112:] & GROW).any()


def test_bad_input_is_named():
    ph = PlaneHeight(device="cpu")
    pts, valid, plane = _scene()
    with pytest.raises(InputError, match="does not match"):
        ph.classify(pts, valid[:10], plane, 1e-3)
    with pytest.raises(InputError, match="classify an image"):
        PlaneHeight(device="cpu").over(np.zeros((3, 2)), np.ones(3), np.ones(3))
    with pytest.raises(InputError, match="seed_sigma"):
        PlaneHeightParams(seed_sigma=-1.0)
