"""The support plane: the table, not the floor under it or a wall of the room behind it.

The scene is ray-cast here (planes and boxes, analytic intersections), not by the simulator:
a small table in a room corner, seen from 1 m at 30 deg elevation, so that the floor and both
walls each hold more pixels of the image than the table does.
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers import extract_scene
from raycast import hit_box, hit_plane, look_at_origin

from weldseam.cloud import CameraIntrinsics, Frame
from weldseam.seam import SeamExtractor

W, H, F = 256, 212, 183.0  # a Kinect v2's field of view at half resolution
TABLE_HALF = (0.4, 0.3)   # m, the table top's half extents (world x, y); its top is z = 0
FLOOR_Z = -0.75
BACK_WALL_Y, SIDE_WALL_X = 0.8, -0.7
BOX = ((-0.06, -0.05, 0.0), (0.06, 0.05, 0.08))  # the object standing on the table (min, max corners)


def _camera(distance=1.0, elevation_deg=30.0, azimuth_deg=-70.0):
    return look_at_origin(distance, elevation_deg, azimuth_deg)


def _corner_scene(seed=0):
    rot, eye = _camera()

    def surfaces(eye, dirs):
        # The table top is a thin slab so that its rim is seen edge-on like a real one.
        return {
            "table": hit_box(eye, dirs, (-TABLE_HALF[0], -TABLE_HALF[1], -0.03), (TABLE_HALF[0], TABLE_HALF[1], 0.0)),
            "box": hit_box(eye, dirs, *BOX),
            "floor": hit_plane(eye, dirs, np.array([0.0, 0.0, 1.0]), FLOOR_Z),
            "back_wall": hit_plane(eye, dirs, np.array([0.0, -1.0, 0.0]), -BACK_WALL_Y),
            "side_wall": hit_plane(eye, dirs, np.array([1.0, 0.0, 0.0]), SIDE_WALL_X),
        }
    return _cast(surfaces, rot, eye, seed)


def _cast(surfaces_of, rot, eye, seed):
    """The organized frame (ToF-like noise) of the nearest of ``surfaces_of(eye, dirs)``'s
    surfaces along each pixel's ray, and each pixel's surface name."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays_cam = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u)], axis=-1).reshape(-1, 3)
    dirs = rays_cam @ rot.T
    surfaces = surfaces_of(eye, dirs)
    names = list(surfaces)
    ts = np.stack([surfaces[n] for n in names], axis=1)
    first = np.argmin(ts, axis=1)
    t = ts[np.arange(len(ts)), first]
    z_cam = t * rays_cam[:, 2]
    rng = np.random.default_rng(seed)
    z_cam = z_cam + rng.normal(0.0, 0.0015 * z_cam ** 2)  # ToF-like noise, sigma = k z^2
    points = (rays_cam * z_cam[:, None]).reshape(H, W, 3).astype(np.float32)
    points[~np.isfinite(t).reshape(H, W)] = np.nan
    label = np.asarray(names)[first].reshape(H, W)
    return Frame(points=points, intrinsics=CameraIntrinsics(W, H, F, F, W / 2, H / 2)), label


def test_the_corner_scene_is_one_where_the_table_is_not_the_largest_plane():
    _, label = _corner_scene()
    counts = {n: int((label == n).sum()) for n in ("table", "floor", "back_wall", "side_wall", "box")}
    # What makes the case: the table is outsized by the floor and by a wall, and a search that
    # stops after three planes never reaches it.
    assert counts["floor"] > counts["table"] and max(counts["back_wall"], counts["side_wall"]) > counts["table"], counts
    assert counts["box"] > 200, counts


@pytest.mark.parametrize("seed", [0, 1])
def test_the_object_on_the_table_is_found_whatever_outsizes_the_table(seed):
    frame, label = _corner_scene(seed)
    result = SeamExtractor(device="cpu")(frame)
    objects = result.debug["object_mask"]
    box = label == "box"
    # What stands on the table is the box (less its rim rows, which the flying-pixel and
    # height tests may take), and not the table top seen from a wall or the floor.
    assert (objects & box).sum() >= 0.8 * box.sum(), (result.reason, (objects & box).sum(), box.sum())
    assert (objects & ~box).sum() <= 0.05 * box.sum(), (objects & ~box).sum()


def test_a_cylinder_in_a_room_corner_gets_its_seam():
    # Simulated at 30 deg elevation, 1.07 m away: the floor and two walls of the room corner
    # each held more pixels than the table, and the seam was "no two parts face each other".
    _, result, s = extract_scene("paper_straight", 740004, "kinect_v2")
    assert result.ok, result.reason
    assert s.recall >= 0.8 and s.path_rms_mm <= 3.0, s


def _platform_scene(seed=0, plate_half=None):
    """A small table seen from 1 m at 40 deg elevation, the floor 0.75 m below it filling the
    rest of the view; on the table a box, or (``plate_half``) a 25 mm plate with the box on it."""
    rot, eye = look_at_origin(1.0, 40.0, -60.0)
    table_half = (0.35, 0.25)

    def surfaces(eye, dirs):
        out = {"table": hit_box(eye, dirs, (-table_half[0], -table_half[1], -0.03), (*table_half, 0.0)),
               "floor": hit_plane(eye, dirs, np.array([0.0, 0.0, 1.0]), FLOOR_Z)}
        lift = 0.0
        if plate_half is not None:
            lift = 0.025
            out["plate"] = hit_box(eye, dirs, (-plate_half[0], -plate_half[1], 0.0), (*plate_half, lift))
        (x0, y0, z0), (x1, y1, z1) = BOX
        out["box"] = hit_box(eye, dirs, (x0, y0, z0 + lift), (x1, y1, z1 + lift))
        return out
    return _cast(surfaces, rot, eye, seed)


def test_a_table_that_the_floor_outsizes_more_than_twice_is_still_the_table():
    frame, label = _platform_scene()
    table, floor = int((label == "table").sum()), int((label == "floor").sum())
    # What makes the case: the table holds less than rival_fraction (0.4) of the floor's pixels.
    assert table < 0.4 * floor, (table, floor)
    result = SeamExtractor(device="cpu")(frame)
    objects = result.debug["object_mask"]
    box = label == "box"
    # The floor as the support would make the table's legs and edge "objects", and the box on
    # the table 0.75 m tall: nothing.
    assert result.debug["table"] == "ransac"
    assert (objects & box).sum() >= 0.8 * box.sum(), (result.reason, (objects & box).sum(), box.sum())
    assert (objects & ~box).sum() <= 0.05 * box.sum(), (objects & ~box).sum()


def test_a_plate_lying_on_the_table_is_an_object_however_large():
    frame, label = _platform_scene(plate_half=(0.22, 0.16))
    plate, table = int((label == "plate").sum()), int((label == "table").sum())
    # The plate holds more pixels than the table around it, and its plane is nearer along the
    # optical axis: taken for the support, it would hide itself and leave the box alone.
    assert plate > 0.4 * table, (plate, table)
    result = SeamExtractor(device="cpu")(frame)
    objects = result.debug["object_mask"]
    plate_px = label == "plate"
    assert (objects & plate_px).sum() >= 0.8 * plate_px.sum(), (result.reason, (objects & plate_px).sum(),
                                                                plate_px.sum())
