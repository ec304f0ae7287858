"""The wide scene profile (issue 13): its ranges, exact truth, and the new sensor effects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from weldseam.cloud import CameraIntrinsics
from weldseam.sim import render_scene
from weldseam.sim._noise import NOISE_MODELS, StereoNoise, apply_noise

WIDE_FAMILIES = ("paper_curved", "paper_inclined", "sphere", "fillet", "lap", "tight_plates")


@pytest.fixture(scope="module")
def wide_scenes():
    """Noise-free wide scenes, one per family (seed 3), rendered once for the module."""
    return {name: render_scene(name, seed=3, noise="none", profile="wide") for name in WIDE_FAMILIES}


def _world(scene) -> np.ndarray:
    """The scene's valid points in the world frame (table top z = 0), ``N x 3``, and their labels."""
    pts = scene.frame.points
    valid = np.isfinite(pts[..., 2])
    cam = scene.truth.camera_to_world
    return pts[valid] @ cam[:3, :3].T + cam[:3, 3], scene.labels[valid]


def test_default_profile_is_classic_and_wide_is_recorded(wide_scenes):
    assert render_scene("plates_straight", seed=0, noise="none").truth.profile == "classic"
    for scene in wide_scenes.values():
        assert scene.truth.profile == "wide"
        assert scene.truth.to_dict()["profile"] == "wide"


@pytest.mark.parametrize("name", WIDE_FAMILIES)
def test_wide_truth_edges_lie_on_the_rendered_surfaces(wide_scenes, name):
    scene = wide_scenes[name]
    truth = scene.truth
    pts = scene.frame.points
    foot = truth.pixel_footprint_m
    n_visible = 0
    for seam in truth.seams:
        for edge, labels in ((seam.edge_a, (2,)), (seam.edge_b, (3,) if truth.joint == "butt" else (2, 3))):
            own = pts[np.isin(scene.labels, labels) & np.isfinite(pts[..., 2])]
            q = edge[seam.visible]
            if len(q) == 0:
                continue
            n_visible += len(q)
            d, _ = cKDTree(own).query(q)
            assert np.median(d) < 1.0 * foot, f"{name}: median {np.median(d) * 1000:.2f} mm"
            assert np.quantile(d, 0.95) < 2.5 * foot, f"{name}: p95 {np.quantile(d, 0.95) * 1000:.2f} mm"
    assert n_visible > 40, name


def test_wide_cameras_stand_where_the_issue_says():
    for seed in range(6):
        for name in ("paper_straight", "sphere"):
            truth = render_scene(name, seed=seed, noise="none", profile="wide").truth
            cam = truth.camera_to_world
            centre = truth.workpiece_to_world[:3, 3]
            d = np.linalg.norm(cam[:3, 3] - centre)
            assert 0.55 <= d <= 1.3, (name, seed, d)  # 0.6-1.2 m from the aim point, which sits within 2 cm
            elevation = np.degrees(np.arcsin((cam[2, 3] - 0.0) / d))
            assert 25.0 <= elevation <= 75.0, (name, seed, elevation)
            # roll: the image x axis stays within 5 deg of horizontal
            assert abs(np.degrees(np.arcsin(cam[2, 0]))) <= 5.5, (name, seed)
            # bodies of revolution: never looking within 25 deg of along their axis
            axis = truth.workpiece_to_world[:3, :3] @ np.array([1.0, 0.0, 0.0])
            view = cam[:3, 3] - centre
            view_h, axis_h = view[:2] / np.linalg.norm(view[:2]), axis[:2] / np.linalg.norm(axis[:2])
            assert abs(float(view_h @ axis_h)) <= np.cos(np.radians(25.0)) + 1e-6, (name, seed)


def test_wide_cylinders_tilts_and_waves_come_from_the_issue_ranges():
    for seed in range(8):
        p = render_scene("paper_inclined", seed=seed, noise="none", profile="wide").truth.family_params
        assert 0.040 <= p["radius_m"] <= 0.080 and 20.0 <= p["tilt_deg"] <= 35.0
        assert 0.150 <= p["length_m"] <= 0.300
    truth = render_scene("paper_curved", seed=5, noise="none", profile="wide").truth
    p = truth.family_params
    assert 0.005 <= p["amplitude_m"] <= 0.015 and p["periods"] in (2, 3, 4)
    # the seam's axial position really waves p["periods"] times round the cylinder, with that amplitude
    wp = np.linalg.inv(truth.workpiece_to_world) @ truth.camera_to_world
    c = truth.seams[0].centerline @ wp[:3, :3].T + wp[:3, 3]
    x = c[:, 0] - c[:, 0].mean()
    assert np.ptp(x) == pytest.approx(2 * p["amplitude_m"], rel=0.02)
    crossings = np.count_nonzero(np.diff(np.sign(x)) != 0) + (np.sign(x[0]) != np.sign(x[-1]))
    assert crossings == 2 * p["periods"]


def test_wide_scenes_have_clutter_clear_of_the_workpiece_a_floor_and_walls(wide_scenes):
    floors = walls = 0
    for name, scene in wide_scenes.items():
        n_clutter = scene.truth.camera_pose["clutter"]
        assert 1 <= n_clutter <= 3, name
        world, labels = _world(scene)
        work = world[(labels == 2) | (labels == 3)]
        clutter = world[labels >= 4]
        if len(clutter):
            d, _ = cKDTree(work[:, :2]).query(clutter[:, :2])
            assert d.min() > 0.03 - 2 * scene.truth.pixel_footprint_m, name
        background = world[labels == 0]
        floors += np.count_nonzero(background[:, 2] < -0.5) > 0.01 * len(world)
        walls += np.count_nonzero(background[:, 2] > 0.05) > 0.01 * len(world)
    assert floors >= len(wide_scenes) // 2, floors  # the floor past the table's edge
    assert walls >= len(wide_scenes) // 2, walls


def test_wide_scenes_are_deterministic_per_seed():
    for camera in ("kinect_v2", "oak_d"):
        a = render_scene("fillet", seed=21, camera=camera, profile="wide")
        b = render_scene("fillet", seed=21, camera=camera, profile="wide")
        c = render_scene("fillet", seed=22, camera=camera, profile="wide")
        assert a.truth.noise in ("tof_mpi", "stereo_filtered")
        np.testing.assert_array_equal(a.frame.points, b.frame.points)
        np.testing.assert_array_equal(a.labels, b.labels)
        assert not np.array_equal(np.nan_to_num(a.frame.points), np.nan_to_num(c.frame.points))


# --------------------------------------------------------------------------- sensor effects

def _quiet_tof(**kw):
    """The tof_mpi model with its random errors off, so only the multipath bias is left."""
    return dataclasses.replace(NOISE_MODELS["tof_mpi"], sigma_a_m=0.0, sigma_b=0.0, sigma_c=0.0, sigma_angle_m=0.0,
                               flying_probability=0.0, dropout=0.0, dark_dropout=0.0, grazing_dropout=0.0,
                               quantization_m=0.0, **kw)


def test_tof_multipath_pulls_ranges_long_near_a_concave_crease_only(wide_scenes):
    scene = wide_scenes["fillet"]
    intr = scene.frame.intrinsics
    depth, normals = scene.depth_true, scene.normals
    albedo = np.full(depth.shape, 0.5, np.float32)

    def measure(model, rho):  # the same random draws each time: the differences are the multipath alone
        return apply_noise(depth, normals, intr, model, np.random.default_rng(0), albedo=np.full_like(albedo, rho))

    mpi, flat = measure(_quiet_tof(), 0.5), measure(_quiet_tof(mpi_gain=0.0), 0.5)
    pts = scene.frame.points  # exact (noise "none")
    seam = np.concatenate([s.centerline for s in scene.truth.seams])
    valid = np.isfinite(depth) & np.isfinite(mpi) & np.isfinite(flat)
    d, _ = cKDTree(seam).query(np.nan_to_num(pts[valid]))
    dist = np.full(depth.shape, np.inf)
    dist[valid] = d
    near = valid & (scene.labels == 2) & (dist > 0.005) & (dist < 0.025)  # the base plate beside the crease
    far_table = valid & (scene.labels == 1) & (dist > 0.3)
    assert near.sum() > 50 and far_table.sum() > 1000
    excess = (mpi - flat) * 1000  # mm of depth
    assert np.median(excess[near]) > 1.0, np.median(excess[near])
    assert excess[near].min() > -0.01  # the indirect light travelled farther: always long
    assert np.quantile(np.abs(excess[far_table]), 0.99) < 0.05
    brighter = (measure(_quiet_tof(), 0.9) - measure(_quiet_tof(mpi_gain=0.0), 0.9)) * 1000
    assert np.median(brighter[near]) > 1.5 * np.median(excess[near])  # grows with the facing surface's albedo


def _plane(z: float, shape=(120, 160)):
    depth = np.full(shape, z, np.float32)
    normals = np.zeros(shape + (3,), np.float32)
    normals[..., 2] = -1.0
    return depth, normals


_INTR = CameraIntrinsics(160, 120, 390.0, 390.0, 79.5, 59.5)
_BARE_STEREO = StereoNoise(name="bare", sigma_disparity_px=0.0, edge_fattening_px=0, hole_fraction=0.0, dropout=0.0)


def test_stereo_texture_failures_take_dark_far_surfaces_and_spare_bright_near_ones():
    model = dataclasses.replace(_BARE_STEREO, texture_threshold=NOISE_MODELS["stereo_filtered"].texture_threshold)
    rng = np.random.default_rng(1)
    kept = {}
    for z, rho in ((0.6, 0.5), (1.2, 0.5), (1.5, 0.08)):
        depth, normals = _plane(z)
        out = apply_noise(depth, normals, _INTR, model, rng, albedo=np.full(depth.shape, rho, np.float32))
        kept[(z, rho)] = float(np.isfinite(out).mean())
    assert kept[(0.6, 0.5)] > 0.97
    assert kept[(1.5, 0.08)] < 0.1
    assert kept[(0.6, 0.5)] > kept[(1.2, 0.5)] > kept[(1.5, 0.08)]
    depth, normals = _plane(0.6)
    bare = apply_noise(depth, normals, _INTR, _BARE_STEREO, rng, albedo=np.full(depth.shape, 0.08, np.float32))
    assert np.isfinite(bare).mean() > 0.99  # the classic model has no texture failures


def test_stereo_median_fills_a_tight_gap_and_keeps_a_wide_one():
    depth, normals = _plane(0.8)
    depth[:, 40] = 0.85          # a one-pixel groove (a tight gap seen from 0.8 m)
    depth[:, 100:112] = 0.85     # a 12-pixel one (a wide gap)
    rng = np.random.default_rng(2)
    bare = apply_noise(depth, normals, _INTR, _BARE_STEREO, rng)
    median = apply_noise(depth, normals, _INTR, dataclasses.replace(_BARE_STEREO, median_px=5), rng)
    rows = slice(10, 110)
    assert np.all(bare[rows, 40] > 0.84)
    assert np.all(np.abs(median[rows, 40] - 0.8) < 0.003)
    assert np.all(median[rows, 102:110] > 0.84)


def test_stereo_speckle_filter_removes_small_islands():
    depth, normals = _plane(0.8)
    for v, u in ((20, 30), (60, 90), (90, 130)):
        depth[v:v + 2, u:u + 2] = 0.7  # 2 x 2 speckles well off the surface
    rng = np.random.default_rng(3)
    bare = apply_noise(depth, normals, _INTR, _BARE_STEREO, rng)
    filtered = apply_noise(depth, normals, _INTR, dataclasses.replace(_BARE_STEREO, speckle_range_px=1.0), rng)
    islands = depth < 0.75
    assert np.isfinite(bare[islands]).all()
    assert not np.isfinite(filtered[islands]).any()
    assert np.isfinite(filtered[5:-5, 5:-5][~islands[5:-5, 5:-5]]).mean() > 0.99
