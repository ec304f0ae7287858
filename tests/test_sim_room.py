"""The simulated camera stands inside the room: a wide-profile room is random and so is the camera's
distance, and before the walls were pushed out where needed a camera could stand behind a wall and
see only its back face a few centimetres away (``fillet/kinect_v2/wide/102``: no valid pixel)."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.sim import render_scene


def _ray_hits(origin: np.ndarray, direction: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Distances along the ray to every triangle it crosses (Moller-Trumbore), ``triangles`` T x 3 x 3."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = b - a, c - a
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return t[hit]


@pytest.mark.parametrize("family,seed,camera", [("fillet", 102, "kinect_v2"), ("paper_curved", 103, "oak_d")])
def test_the_camera_stands_inside_the_room_and_sees_the_workpiece(family, seed, camera):
    scene = render_scene(family, seed=seed, camera=camera, noise="none", profile="wide")
    room = next(m for m in scene.meshes if m.name == "room")
    world = room.mesh.vertices @ room.pose[:3, :3].T + room.pose[:3, 3]
    triangles = world[room.mesh.faces]
    eye = scene.truth.camera_to_world[:3, 3]
    for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        hits = _ray_hits(eye, np.array([np.cos(ang), np.sin(ang), 0.0]), triangles)
        assert len(hits) > 0, f"no wall at {np.degrees(ang):.0f} deg: the camera is outside the room"
        assert hits.min() >= 0.3 - 1e-9, f"a wall {hits.min():.2f} m from the camera at {np.degrees(ang):.0f} deg"
    assert sum(seam.visible.sum() for seam in scene.truth.seams) > 50
    valid = np.isfinite(scene.frame.points[..., 2])
    assert valid.mean() > 0.5 and np.median(scene.depth_true[valid]) > 0.5
