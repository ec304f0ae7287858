"""Merged scans: a robot-mounted depth sensor sweeps above the part, its views merged in the world frame.

Many welding cells carry the sensor on the robot and merge several views into
one unorganized cloud in the robot's base frame (z up, metres), saved without a
sensor pose (PCD ``VIEWPOINT 0 0 0 1 0 0 0``). :func:`render_scan` simulates
that with the scene machinery of :mod:`weldseam.sim._scene`: one layout (room,
table, workpiece, clutter), then ``views`` sensor poses on a straight pass over
the workpiece, each rendered by the same ray caster with its own noise draw,
back-projected and moved into the world frame.

Sweep geometry: the sensor travels at ``height`` above the workpiece centre
along a horizontal line through the point above it, from the side the scene's
own camera stands on to the opposite side; view ``k`` sits at
``t_k = -1 + 2k / (views - 1)`` of the way (``t = 0`` for one view), offset
``t_k * height * tan(sweep / 2)`` along the line, and looks at the workpiece
centre. The elevation of the line of sight therefore runs from
``90 - sweep / 2`` over ``90`` back to ``90 - sweep / 2`` degrees.

Scanning software usually thins and crops the merged cloud; ``voxel`` (m)
replaces the points of each voxel by their centroid, ``crop`` (m) keeps a box
of that half-width around the workpiece centre, from 5 cm below the table top
up to ``crop`` above it.

Ground truth is in the world frame of the cloud (``camera_pose["frame"] ==
"world"``, ``camera_to_world`` the identity, each view's pose in
``camera_pose["views"]``); a seam sample is visible when at least one view sees
it (the test of ``_seam_visibility``).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from weldseam.cloud import depth_to_points
from weldseam.errors import InputError
from weldseam.sim._cameras import look_at
from weldseam.sim._scene import (_STREAM_CAMERA, _STREAM_NOISE, _layout, _resolve, _rng, _seam_visibility,
                                 _shade)
from weldseam.sim._truth import GroundTruth, SeamTruth, truth_paths
from weldseam.sim._families import family as family_spec

DEFAULT_VIEWS = 5
DEFAULT_SWEEP_DEG = 70.0
CROP_BELOW_TABLE_M = 0.05


@dataclass
class SimScan:
    """A merged scan: ``points (N, 3)`` float32 world frame, ``labels (N,)`` uint8 (as the label image's
    values: 0 background, 1 table, 2 half A, 3 half B, 4+ clutter), ``view (N,)`` uint8 view index, truth."""

    points: np.ndarray
    labels: np.ndarray
    view: np.ndarray
    truth: GroundTruth
    views: list[np.ndarray]


def _sweep_poses(target: np.ndarray, azimuth_deg: float, views: int, height: float, sweep_deg: float,
                 rng: np.random.Generator) -> list[np.ndarray]:
    a = np.deg2rad(azimuth_deg)
    along = np.array([np.cos(a), np.sin(a), 0.0])
    half = np.tan(np.deg2rad(sweep_deg) / 2.0) * height
    ts = [0.0] if views == 1 else np.linspace(-1.0, 1.0, views)
    poses = []
    for t in ts:
        # A robot path is not perfectly straight: a few mm off the line, a degree of roll.
        wobble = rng.normal(0.0, 0.003, 3)
        position = target + np.array([0.0, 0.0, height]) - t * half * along + wobble
        pose = look_at(position, target + rng.uniform(-0.01, 0.01, 3), float(np.deg2rad(rng.uniform(-2, 2))))
        if np.linalg.norm(np.cross(pose[:3, 2], [0.0, 0.0, 1.0])) < 1e-6:  # straight down: keep x along the pass
            pose[:3, 0], pose[:3, 1] = along, np.cross(pose[:3, 2], along)
        poses.append(pose)
    return poses


def voxel_thin(points: np.ndarray, leaf: float, *keep: np.ndarray) -> tuple[np.ndarray, ...]:
    """Centroid of the points of each ``leaf``-sized voxel, plus the first point's values of ``keep`` arrays."""
    key = np.floor(points / leaf).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    uniq, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    count = np.bincount(inverse, minlength=len(uniq)).astype(np.float64)
    centroids = np.stack([np.bincount(inverse, points[:, k], minlength=len(uniq)) / count for k in range(3)], axis=1)
    return (centroids.astype(np.float32),) + tuple(a[first] for a in keep)


def render_scan(family: str, seed: int = 0, views: int = DEFAULT_VIEWS, camera: str = "kinect_v2",
                noise=None, height: float | None = None, sweep_deg: float = DEFAULT_SWEEP_DEG,
                gap: float | None = None, clutter: int | None = None, voxel: float | None = None,
                crop: float | None = None, device: str = "cpu", systematic=None,
                base_to_world: np.ndarray | None = None) -> SimScan:
    """Render ``views`` views of one seeded scene on a sweep above the workpiece and merge them.

    ``height`` (m above the workpiece centre) defaults to the camera's working
    distance +-10 %; ``sweep_deg`` is the full angle the pass spans seen from
    the workpiece (0 = every view from straight above). ``voxel`` and ``crop``
    (m) thin and crop the merged cloud (None = not). ``base_to_world`` (4 x 4,
    default identity) is the robot base's pose in the table frame: the cloud and
    its truth are given in the base frame, so a tilted base gives a table that
    is not the base's z = 0 plane.
    """
    if not (1 <= int(views) <= 64):
        raise InputError(f"views {views} is outside 1-64")
    if not (0.0 <= sweep_deg < 170.0):
        raise InputError(f"sweep {sweep_deg} deg is outside 0-170 deg")
    if voxel is not None and not (1e-4 <= voxel <= 0.05):
        raise InputError(f"voxel {voxel} m is outside 0.0001-0.05 m")
    if crop is not None and not (0.05 <= crop <= 5.0):
        raise InputError(f"crop {crop} m is outside 0.05-5 m")
    cam, model, systematic, renderer = _resolve(camera, noise, systematic, device)
    layout = _layout(family, seed, cam, renderer, model, distance=None, elevation_deg=None, azimuth_deg=None,
                     gap=gap, clutter=clutter)
    rng = _rng(seed, family, _STREAM_CAMERA, 1)
    h = float(np.clip(cam.distance_m * rng.uniform(0.9, 1.1), 0.4, 1.5)) if height is None else float(height)
    if not (0.1 <= h <= 5.0):
        raise InputError(f"sensor height {h} m is outside 0.1-5 m")
    wpc = layout.workpiece
    target = np.array([layout.centre_xy[0], layout.centre_xy[1], 0.5 * wpc.height()])
    poses = _sweep_poses(target, float(layout.camera_pose["azimuth_deg"]), int(views), h, float(sweep_deg), rng)
    meshes = layout.meshes(0.0)
    intr = renderer.intrinsics
    clouds, labels, view_ids = [], [], []
    for k, pose in enumerate(poses):
        out = renderer.render(meshes, pose)
        depth = _shade(dataclasses.replace(layout, camera_to_world=pose), meshes, out, renderer, model, systematic,
                       _rng(seed, family, _STREAM_NOISE, k), intr)
        pts = depth_to_points(depth, intr)
        ok = np.isfinite(pts).all(axis=-1)
        clouds.append(pts[ok].astype(np.float64) @ pose[:3, :3].T + pose[:3, 3])
        labels.append(out.labels[ok])
        view_ids.append(np.full(int(ok.sum()), k, dtype=np.uint8))
    world = np.concatenate(clouds)
    lab = np.concatenate(labels)
    vid = np.concatenate(view_ids)
    if crop is not None:
        c = target[:2]
        keep = (np.abs(world[:, 0] - c[0]) <= crop) & (np.abs(world[:, 1] - c[1]) <= crop) \
            & (world[:, 2] >= -CROP_BELOW_TABLE_M) & (world[:, 2] <= crop)
        world, lab, vid = world[keep], lab[keep], vid[keep]
    if voxel is not None:
        pts32, lab, vid = voxel_thin(world, float(voxel), lab, vid)
        world = pts32.astype(np.float64)
    # Truth: the seams in the world frame, visible when any view sees them.
    pose_wp = layout.workpiece_pose(0.0)
    seams_world = [curve.transformed(pose_wp) for curve in wpc.seams]
    seen = [np.zeros(len(w.centerline), dtype=bool) for w in seams_world]
    for pose in poses:
        for s, v in zip(seen, _seam_visibility(renderer, meshes, pose, seams_world, model)):
            s |= v
    world_to_base = np.eye(4) if base_to_world is None else np.linalg.inv(np.asarray(base_to_world, float))
    r, t = world_to_base[:3, :3], world_to_base[:3, 3]
    seams = [SeamTruth(w.centerline @ r.T + t, vis, w.torch_dir @ r.T, w.edge_a @ r.T + t, w.edge_b @ r.T + t,
                       w.gap_m, w.closed) for w, vis in zip(seams_world, seen)]
    views_in_base = [world_to_base @ p for p in poses]
    truth = GroundTruth(
        family=family, seed=int(seed), camera=cam.name, noise=model.name, joint=wpc.joint, gap_m=wpc.gap_m,
        intrinsics=intr, camera_to_world=np.eye(4), pixel_footprint_m=float(intr.footprint(h)), seams=seams,
        labels_file="", workpiece_to_world=world_to_base @ pose_wp,
        systematic=None if systematic is None else systematic.to_dict(),
        noise_params=dataclasses.asdict(model),
        camera_pose={"frame": "world", "kind": "scan_sweep", "views": [p.tolist() for p in views_in_base],
                     "height_m": h, "sweep_deg": float(sweep_deg), "voxel_m": voxel, "crop_m": crop,
                     "base_to_world": (np.eye(4) if base_to_world is None else np.asarray(base_to_world)).tolist(),
                     "clutter": layout.camera_pose.get("clutter", 0)},
        family_params=dict(wpc.params), description=family_spec(family).description)
    points = (world @ r.T + t).astype(np.float32)
    return SimScan(points, lab.astype(np.uint8), vid, truth, views_in_base)


def save_scan(scan: SimScan, out_pcd_path: str | os.PathLike, encoding: str = "binary_compressed") -> None:
    """Write ``<stem>.pcd`` (x y z label, unorganized, ``VIEWPOINT 0 0 0 1 0 0 0``) and ``<stem>.gt.json``.

    ``label`` is PCL's PointXYZL field (uint32), the truth label of each point.
    The ground truth goes first, the cloud last, each atomically.
    """
    from pypcd4 import Encoding, PointCloud

    from weldseam.fileio import write_with

    out = os.fspath(out_pcd_path)
    if not out.lower().endswith(".pcd"):
        raise InputError("the simulated scan is written as PCD; name the output *.pcd", out)
    enc = {"ascii": Encoding.ASCII, "binary": Encoding.BINARY,
           "binary_compressed": Encoding.BINARY_COMPRESSED}[encoding]
    gt_path, _ = truth_paths(out)
    scan.truth.to_json(gt_path)
    p = scan.points
    pc = PointCloud.from_points([p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy(), scan.labels.astype(np.uint32)],
                                ("x", "y", "z", "label"), (np.float32, np.float32, np.float32, np.uint32))
    write_with(out, lambda tmp: pc.save(str(tmp), encoding=enc))
