"""The low-level renderer and the sensor models on geometry whose answer is known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.cloud import CameraIntrinsics
from weldseam.sim import (Renderer, SceneMesh, StereoNoise, SystematicBias, ToFNoise, apply_noise, box, look_at,
                          render_scene)
from weldseam.sim._noise import ray_geometry

SMALL = CameraIntrinsics(160, 120, 140.0, 140.0, 79.5, 59.5)
DEVICES = ["cpu", pytest.param("cuda:0", marks=pytest.mark.cuda)]


def _plate_scene():
    floor = SceneMesh(box((4.0, 4.0, 0.02), (0.0, 0.0, -0.01)), label=1, albedo=0.5)
    block = SceneMesh(box((0.1, 0.1, 0.1), (0.0, 0.0, 0.05)), label=2, albedo=0.5)
    down = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]))
    return [floor, block], down


@pytest.mark.parametrize("device", DEVICES)
def test_depth_labels_normals_of_a_block_on_a_floor(device):
    meshes, cam = _plate_scene()
    out = Renderer(SMALL, device).render(meshes, cam)
    cv, cu = 60, 80  # near the principal point: the block's top at 1.0 - 0.1 m
    assert out.labels[cv, cu] == 2 and out.mesh_index[cv, cu] == 1
    assert out.depth[cv, cu] == pytest.approx(0.9, abs=1e-5)
    np.testing.assert_allclose(out.normals[cv, cu], [0.0, 0.0, -1.0], atol=1e-5)  # facing the camera
    corner = (5, 5)
    assert out.labels[corner] == 1 and out.depth[corner] == pytest.approx(1.0, abs=1e-5)
    # the block's top spans 0.1 m at 0.9 m: 0.1 / 0.9 * 140 px
    width = np.count_nonzero(out.labels[cv] == 2)
    assert abs(width - 0.1 / 0.9 * 140) <= 2


def test_moving_group_and_cached_layers_give_fresh_answers():
    meshes, cam = _plate_scene()
    r = Renderer(SMALL, "cpu")
    first = r.render(meshes, cam)
    moved = np.eye(4)
    moved[:3, 3] = [0.2, 0.0, 0.0]
    shifted = [meshes[0], SceneMesh(meshes[1].mesh, 2, moved, 0.5)]
    second = r.render(shifted, cam)
    fresh = Renderer(SMALL, "cpu").render(shifted, cam)
    np.testing.assert_array_equal(second.depth, fresh.depth)
    np.testing.assert_array_equal(second.labels, fresh.labels)
    assert not np.array_equal(first.labels, second.labels)
    again = r.render(meshes, cam)
    np.testing.assert_array_equal(again.depth, first.depth)
    np.testing.assert_array_equal(again.normals, first.normals)


def test_blocked_segments():
    meshes, cam = _plate_scene()
    r = Renderer(SMALL, "cpu")
    origin = np.array([0.0, 0.0, 1.0])
    targets = np.array([[0.0, 0.0, 0.0],     # under the block: hidden
                        [0.0, 0.0, 0.1],     # on its top: seen
                        [0.5, 0.5, 0.0]])    # open floor: seen
    np.testing.assert_array_equal(r.blocked(meshes, origin, targets), [True, False, False])


def test_systematic_bias_is_the_documented_formula():
    meshes, cam = _plate_scene()
    out = Renderer(SMALL, "cpu").render(meshes, cam)
    bias = SystematicBias(offset_m=0.003, range_gain=0.01, corner_gain=0.02, wiggle_m=0.0)
    z = apply_noise(out.depth, out.normals, SMALL, "none", np.random.default_rng(0), systematic=bias)
    _, range_per_z, corner2 = ray_geometry(SMALL)
    r_true = out.depth * range_per_z
    expected = 0.003 + 0.01 * r_true + 0.02 * r_true * corner2
    np.testing.assert_allclose(z * range_per_z - r_true, expected, atol=2e-6)
    assert corner2[0, 0] == pytest.approx(1.0, abs=0.02) and corner2[60, 80] < 1e-3
    # the known bias is also available for any camera-frame point
    pts = np.array([[0.0, 0.0, 1.0], [0.5, 0.3, 1.0]])
    b = bias.bias_at(pts, SMALL)
    assert b[0] == pytest.approx(0.003 + 0.01 * 1.0, abs=1e-4) and b[1] > b[0]


def test_stereo_depth_comes_in_disparity_steps_with_shadows():
    scene = render_scene("cone", seed=1, camera="oak_d", clutter=2)
    intr = scene.frame.intrinsics
    model = StereoNoise()
    fb = intr.fx * model.baseline_m
    z = scene.frame.points[..., 2]
    d = fb / z[np.isfinite(z)]
    steps = d * 2 ** model.subpixel_bits
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    # occlusion shadows: exact surface there, but no stereo depth
    exact = np.isfinite(scene.depth_true)
    lost = exact & ~np.isfinite(z)
    assert 0.01 < lost.mean() < 0.3


def test_tof_drops_grazing_surfaces_and_mixes_at_edges():
    floor = SceneMesh(box((30.0, 30.0, 0.02), (0.0, 0.0, -0.01)), 1, albedo=0.5)
    cam = look_at(np.array([0.0, -1.0, 0.3]), np.array([0.0, 2.0, 0.0]))  # low, up to the horizon
    out = Renderer(SMALL, "cpu").render([floor], cam)
    _, range_per_z, _ = ray_geometry(SMALL)
    z = apply_noise(out.depth, out.normals, SMALL, ToFNoise(), np.random.default_rng(1))
    cos = np.abs(np.einsum("hwk,hwk->hw", np.nan_to_num(out.normals), ray_geometry(SMALL)[0]))
    grazing = np.isfinite(out.depth) & (cos < np.cos(np.deg2rad(83)))
    assert grazing.sum() > 100 and not np.isfinite(z[grazing]).any()
    near = np.isfinite(out.depth) & (cos > np.cos(np.deg2rad(68))) & (out.depth * range_per_z < 4.0)
    assert near.sum() > 100
    assert np.isfinite(z[near]).mean() > 0.9


def test_tof_flying_pixels_lie_between_foreground_and_background():
    meshes, cam = _plate_scene()
    out = Renderer(SMALL, "cpu").render(meshes, cam)
    z = apply_noise(out.depth, out.normals, SMALL, ToFNoise(multipath_m=0.0), np.random.default_rng(3))
    between = np.isfinite(z) & (z > 0.9 + 0.02) & (z < 1.0 - 0.02)
    assert between.sum() > 5
    # only next to the block's outline
    edge = np.zeros_like(between)
    lab = out.labels
    edge[:, 1:] |= lab[:, 1:] != lab[:, :-1]
    edge[:, :-1] |= lab[:, 1:] != lab[:, :-1]
    edge[1:] |= lab[1:] != lab[:-1]
    edge[:-1] |= lab[1:] != lab[:-1]
    assert np.all(edge[between])


@pytest.mark.parametrize("noise", [ToFNoise(), StereoNoise()], ids=["tof", "stereo"])
def test_a_kept_scene_memo_gives_what_a_fresh_noise_pass_gives(noise):
    """A still scene's frames keep the scene's share of the noise model (apply_noise's memo);
    with the same random draws, a frame from the memo is the frame a fresh pass gives."""
    meshes, cam = _plate_scene()
    out = Renderer(SMALL, "cpu").render(meshes, cam)
    bias = SystematicBias()
    memo: dict = {}
    for seed in (5, 6, 7):
        kept = apply_noise(out.depth, out.normals, SMALL, noise, np.random.default_rng(seed), systematic=bias,
                           memo=memo)
        fresh = apply_noise(out.depth, out.normals, SMALL, noise, np.random.default_rng(seed), systematic=bias)
        np.testing.assert_array_equal(kept, fresh)
        assert np.isfinite(kept).sum() > 1000
    assert "range" in memo


@pytest.mark.parametrize("device", DEVICES)
def test_render_scene_on_device(device):
    s = render_scene("tight_plates", seed=2, noise="none", device=device, clutter=0)
    assert s.frame.valid.mean() > 0.5 and np.any(s.labels == 2)


def test_render_unpacks_as_depth_labels_normals():
    meshes, cam = _plate_scene()
    depth, labels, normals = Renderer(SMALL, "cpu").render(meshes, cam)
    assert depth.shape == labels.shape == normals.shape[:2] == (120, 160)
    assert depth.dtype == np.float32 and labels.dtype == np.uint8 and normals.dtype == np.float32


def test_incremental_composite_matches_a_fresh_render_along_a_path():
    meshes, cam = _plate_scene()
    r = Renderer(SMALL, "cpu")
    for x in (0.0, 0.05, 0.3, 0.31, -0.2):
        pose = np.eye(4)
        pose[:3, 3] = [x, 0.5 * x, 0.0]
        scene = [meshes[0], SceneMesh(meshes[1].mesh, 2, pose, 0.5)]
        got = r.render(scene, cam)
        want = Renderer(SMALL, "cpu").render(scene, cam)
        np.testing.assert_array_equal(got.depth, want.depth)
        np.testing.assert_array_equal(got.mesh_index, want.mesh_index)
        np.testing.assert_array_equal(got.normals, want.normals)
    relabelled = [meshes[0], SceneMesh(meshes[1].mesh, 9, pose, 0.5)]
    assert np.any(r.render(relabelled, cam).labels == 9)
