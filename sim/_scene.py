"""Scenes: a room, a welding table, the workpiece, clutter and a camera; rendered with noise.

World frame: table top at z = 0, z up, the table centred on the origin. Every
random choice comes from numpy Generators seeded by ``(seed, family, stream)``,
one stream per concern (workpiece, layout, camera, clutter, noise), so fixing
the camera distance does not change the workpiece and the same seed always
gives the same arrays.
"""

from __future__ import annotations

import functools
import os
import zlib
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from weldseam.cloud import CameraIntrinsics, Frame, depth_to_points
from weldseam.errors import InputError
from weldseam.sim._cameras import CameraModel, camera as camera_model, place_camera
from weldseam.sim._families import Workpiece, family as family_spec
from weldseam.sim._mesh import TriMesh, box, cylinder, sphere
from weldseam.sim._noise import (NoiseModel, SystematicBias, apply_noise, needs_shadow, noise_model)
from weldseam.sim._profiles import SceneProfile, profile as scene_profile
from weldseam.sim._render import Renderer, SceneMesh, rigid_inverse
from weldseam.sim._truth import (LABEL_CLUTTER, LABEL_HALF_A, LABEL_HALF_B, LABEL_NONE, LABEL_TABLE, GroundTruth,
                                 SeamTruth, truth_paths)

TABLE_HEIGHT_M = 0.75
CLUTTER_CLEARANCE_M = 0.03
VISIBLE_MAX_ANGLE_DEG = 75.0
_STREAM_WORKPIECE, _STREAM_LAYOUT, _STREAM_CAMERA, _STREAM_CLUTTER, _STREAM_NOISE = 1, 2, 3, 4, 5


def _rng(seed: int, name: str, stream: int, *extra: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(name.encode()), stream, *extra])


@dataclass
class SimScene:
    """One simulated capture: the cloud, its ground truth and what was rendered."""

    frame: Frame                 # organized H x W x 3 float32, NaN invalid, camera frame
    truth: GroundTruth
    labels: np.ndarray           # H x W uint8 (0 background, 1 table, 2 half A, 3 half B, 4+ clutter)
    depth_true: np.ndarray       # H x W float32 exact depth before sensor errors
    normals: np.ndarray          # H x W x 3 float32 exact surface normals, camera frame
    meshes: list[SceneMesh] = field(default_factory=list)


@dataclass(frozen=True)
class _Motion:
    """Workpiece motion on the table: back and forth along ``direction`` within ``span_m``, turning."""

    speed_m_s: float
    angular_speed_rad_s: float
    direction: np.ndarray
    span_m: float
    start_m: float

    def offset(self, t: float) -> tuple[np.ndarray, float]:
        if self.speed_m_s == 0 or self.span_m <= 0:
            s = 0.0
        else:  # triangle wave: constant speed, turning at +-span/2
            period = 2 * self.span_m
            x = (self.start_m + self.span_m / 2 + self.speed_m_s * t) % period
            s = (x if x <= self.span_m else period - x) - self.span_m / 2
        return s * self.direction, self.angular_speed_rad_s * t


@dataclass
class _Layout:
    workpiece: Workpiece
    static: list[SceneMesh]
    centre_xy: np.ndarray
    yaw0: float
    camera_to_world: np.ndarray
    camera_pose: dict
    albedo_a: float
    albedo_b: float
    motion: _Motion | None = None
    profile: str = "classic"

    def workpiece_pose(self, t: float = 0.0) -> np.ndarray:
        offset, dyaw = self.motion.offset(t) if self.motion else (np.zeros(2), 0.0)
        return _pose_xy_yaw(self.centre_xy + offset, self.yaw0 + dyaw)

    def meshes(self, t: float = 0.0) -> list[SceneMesh]:
        pose = self.workpiece_pose(t)
        return self.static + [SceneMesh(self.workpiece.half_a, LABEL_HALF_A, pose, self.albedo_a, "half_a"),
                              SceneMesh(self.workpiece.half_b, LABEL_HALF_B, pose, self.albedo_b, "half_b")]


def _pose_xy_yaw(xy: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:2, 3] = xy
    return pose


# --------------------------------------------------------------------------- layout

@dataclass(frozen=True)
class _Room:
    """The room's box: ``size`` (x, y, z) in its own frame, centred on ``centre_xy`` there, turned by
    ``yaw`` about the world's z axis (its floor at the table's feet)."""

    size: tuple[float, float, float]
    centre_xy: tuple[float, float]
    yaw: float
    cell: float | None

    def mesh(self) -> TriMesh:
        room = box(self.size, (self.centre_xy[0], self.centre_xy[1], -TABLE_HEIGHT_M + self.size[2] / 2),
                   cell=self.cell)
        return room.transformed(_pose_xy_yaw(np.zeros(2), self.yaw)) if self.yaw else room

    def around(self, point_xy: np.ndarray, margin: float) -> "_Room":
        """This room, its walls pushed out where needed to stand ``margin`` past ``point_xy``."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        local = np.array([c * point_xy[0] + s * point_xy[1], -s * point_xy[0] + c * point_xy[1]])
        half = np.array(self.size[:2]) / 2
        lo, hi = np.array(self.centre_xy) - half, np.array(self.centre_xy) + half
        if np.all(local - margin >= lo) and np.all(local + margin <= hi):
            return self
        lo, hi = np.minimum(lo, local - margin), np.maximum(hi, local + margin)
        size, centre = hi - lo, (lo + hi) / 2
        return _Room((float(size[0]), float(size[1]), self.size[2]), (float(centre[0]), float(centre[1])),
                     self.yaw, self.cell)


# Cameras stand at least this far inside every wall: a random room and a random camera distance could
# otherwise put the camera behind a wall, seeing only the wall's back face a few cm away.
CAMERA_WALL_CLEARANCE_M = 0.3


def _room_and_table(rng: np.random.Generator, prof: SceneProfile) -> tuple[list[SceneMesh], np.ndarray, _Room]:
    tx, ty = float(rng.uniform(1.2, 1.6)), float(rng.uniform(0.8, 1.0))
    top_t = 0.04
    table = [box((tx, ty, top_t), (0.0, 0.0, -top_t / 2))]
    leg = 0.05
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.append(box((leg, leg, TABLE_HEIGHT_M - top_t),
                             (sx * (tx / 2 - 0.08), sy * (ty / 2 - 0.08), -top_t - (TABLE_HEIGHT_M - top_t) / 2)))
    rx, ry = float(rng.uniform(*prof.room_m)), float(rng.uniform(*prof.room_m))
    height = 2.6
    if not prof.room_yaw:
        ox, oy = rng.uniform(-prof.room_offset_m, prof.room_offset_m, 2)
        room = _Room((rx, ry, height), (float(ox), float(oy)), 0.0, None)
    else:  # the table stands anywhere in the room, turned: walls 0.2 m or more past its corners
        reach = 0.5 * float(np.hypot(tx, ty)) + 0.2
        ox, oy = (float(rng.uniform(-1, 1)) * max(0.0, min(prof.room_offset_m, r / 2 - reach)) for r in (rx, ry))
        yaw = float(rng.uniform(0, 2 * np.pi))
        room = _Room((rx, ry, height), (ox, oy), yaw, 0.5)
    meshes = [SceneMesh(room.mesh(), LABEL_NONE, albedo=float(rng.uniform(0.4, 0.8)), name="room"),
              SceneMesh(TriMesh.merge(table), LABEL_TABLE, albedo=float(rng.uniform(0.3, 0.6)), name="table")]
    return meshes, np.array([tx, ty]), room


def _clutter_object(rng: np.random.Generator) -> tuple[TriMesh, float, str]:
    """A clutter mesh resting on z = 0 around the origin and its plan radius."""
    kind = ("box", "cylinder", "sphere")[int(rng.integers(0, 3))]
    if kind == "box":
        sx, sy, sz = rng.uniform(0.03, 0.15, 3)
        mesh = box((sx, sy, sz), (0.0, 0.0, sz / 2))
        yaw = float(rng.uniform(0, np.pi))
        mesh = mesh.transformed(_pose_xy_yaw(np.zeros(2), yaw))
        return mesh, float(np.hypot(sx, sy) / 2), kind
    if kind == "cylinder":
        r, h = float(rng.uniform(0.02, 0.06)), float(rng.uniform(0.03, 0.15))
        if rng.random() < 0.5:
            return cylinder(r, 0.0, h, 64), r, "cylinder"
        mesh = cylinder(r, -h / 2, h / 2, 64)
        lying = np.eye(4)
        lying[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
        lying[2, 3] = r
        mesh = mesh.transformed(lying).transformed(_pose_xy_yaw(np.zeros(2), float(rng.uniform(0, np.pi))))
        return mesh, float(np.hypot(h, 2 * r) / 2), "cylinder_lying"
    r = float(rng.uniform(0.02, 0.07))
    return sphere(r, (0.0, 0.0, r), 48), r, kind


def _distance_to_footprint(points_xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, poses: list[np.ndarray]) -> float:
    """Smallest plan distance from a point to the workpiece footprint rectangle over all poses."""
    best = np.inf
    for pose in poses:
        local = rigid_inverse(pose)
        p = local[:2, :2] @ points_xy + local[:2, 3]
        d = np.maximum(np.maximum(lo - p, 0.0), p - hi)
        best = min(best, float(np.hypot(*d)))
    return best


def _place_clutter(rng: np.random.Generator, count: int, workpiece: Workpiece, poses: list[np.ndarray],
                   table_xy: np.ndarray, camera_azimuth_deg: float, centre_xy: np.ndarray) -> list[SceneMesh]:
    lo, hi = workpiece.footprint()
    placed: list[tuple[np.ndarray, float]] = []
    out = []
    for i in range(count):
        mesh, radius, kind = _clutter_object(rng)
        for _ in range(200):
            ang = float(rng.uniform(0, 2 * np.pi))
            # keep the line of sight from the camera to the workpiece free
            if abs((np.rad2deg(ang) - camera_azimuth_deg + 180) % 360 - 180) < 35:
                continue
            dist = float(rng.uniform(0.12, 0.40)) + radius
            xy = centre_xy + dist * np.array([np.cos(ang), np.sin(ang)])
            if np.any(np.abs(xy) > table_xy / 2 - radius - 0.02):
                continue
            if _distance_to_footprint(xy, lo, hi, poses) < radius + CLUTTER_CLEARANCE_M:
                continue
            if any(np.hypot(*(xy - q)) < radius + rq + 0.01 for q, rq in placed):
                continue
            placed.append((xy, radius))
            out.append(SceneMesh(mesh.translated((xy[0], xy[1], 0.0)), LABEL_CLUTTER + i,
                                 albedo=float(rng.uniform(0.05, 0.9)), name=f"clutter_{i}_{kind}"))
            break
    return out


def _aim_camera(rng: np.random.Generator, target: np.ndarray, cam: CameraModel, workpiece: Workpiece,
                pose: np.ndarray, renderer: Renderer, model: NoiseModel, distance: float | None,
                elevation_deg: float | None, azimuth_deg: float | None, tries: int = 12,
                min_visible: float = 0.2, prof: SceneProfile | None = None) -> tuple[np.ndarray, dict]:
    """Draw camera poses until one sees at least ``min_visible`` of the seam samples.

    An operator mounts the camera where it sees the joint: a lap seam seen from
    the top plate's side, or a T joint's far corner, is hidden entirely. Draws
    that the caller fixed are kept; the best of ``tries`` wins if none passes.
    """
    parts = [SceneMesh(workpiece.half_a, LABEL_HALF_A, pose), SceneMesh(workpiece.half_b, LABEL_HALF_B, pose)]
    seams = [c.transformed(pose) for c in workpiece.seams]
    total = sum(len(c.centerline) for c in seams)
    fixed = distance is not None and elevation_deg is not None and azimuth_deg is not None
    prof = prof or scene_profile(None)
    kw: dict = {"distance_range_m": prof.distance_m, "elevation_range_deg": prof.elevation_deg,
                "roll_max_deg": prof.roll_deg}
    if workpiece.axis is not None and prof.revolution_azimuth_deg is not None:
        axis = pose[:3, :3] @ np.asarray(workpiece.axis, float)
        kw.update(axis_azimuth_deg=float(np.degrees(np.arctan2(axis[1], axis[0]))),
                  off_perpendicular_deg=prof.revolution_azimuth_deg)
    best = None
    for _ in range(1 if fixed else tries):
        cam_pose, info = place_camera(rng, target, cam.distance_m, distance, elevation_deg, azimuth_deg, **kw)
        seen = sum(int(v.sum()) for v in _seam_visibility(renderer, parts, cam_pose, seams, model)) / total
        if best is None or seen > best[0]:
            best = (seen, cam_pose, info)
        if seen >= min_visible:
            break
    return best[1], best[2]


def _mounted_camera(camera_to_world: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, dict]:
    """A fixed camera pose (4 x 4, camera -> world) and how it stands relative to ``target``."""
    pose = np.asarray(camera_to_world, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)) \
            or not np.allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-6) \
            or np.linalg.det(pose[:3, :3]) < 0 or not np.allclose(pose[3], [0, 0, 0, 1]):
        raise InputError("camera_to_world must be a 4 x 4 rigid transform (rotation and translation)")
    rel = pose[:3, 3] - target
    d = float(np.linalg.norm(rel))
    return pose.copy(), {"mounted": True, "distance_m": d,
                         "elevation_deg": float(np.degrees(np.arcsin(np.clip(rel[2] / max(d, 1e-9), -1, 1)))),
                         "azimuth_deg": float(np.degrees(np.arctan2(rel[1], rel[0])) % 360.0),
                         "aim_offset_m": [0.0, 0.0, 0.0], "roll_deg": 0.0}


def _layout(fam_name: str, seed: int, cam: CameraModel, renderer: Renderer, model: NoiseModel, *,
            distance: float | None, elevation_deg: float | None,
            azimuth_deg: float | None, gap: float | None, clutter: int | None,
            motion: dict | None = None, camera_to_world: np.ndarray | None = None,
            profile: str | SceneProfile | None = None) -> _Layout:
    fam = family_spec(fam_name)
    prof = scene_profile(profile)
    if gap is not None and not (0.0 <= gap <= 0.05):
        raise InputError(f"gap {gap} m is outside 0-0.05 m")
    if clutter is not None and not (0 <= clutter <= 3):
        raise InputError(f"clutter count {clutter} is outside 0-3")
    wp_rng = _rng(seed, fam_name, _STREAM_WORKPIECE)
    workpiece = fam.build(wp_rng, gap=gap, ranges=prof.cylinder) if fam.cylinder else fam.build(wp_rng, gap=gap)
    rng = _rng(seed, fam_name, _STREAM_LAYOUT)
    static, table_xy, room = _room_and_table(rng, prof)
    radius = float(np.sqrt(rng.uniform(0, 1))) * 0.10
    ang = float(rng.uniform(0, 2 * np.pi))
    centre_xy = radius * np.array([np.cos(ang), np.sin(ang)])
    yaw0 = float(rng.uniform(0, 2 * np.pi))
    if prof.anywhere_on_table:  # a table edge and the floor past it come into view
        lo, hi = workpiece.footprint()
        reach = 0.5 * float(np.hypot(*(hi - lo))) + prof.table_margin_m
        if motion is not None:
            reach += 0.5 * float(motion["span_m"])
        half = np.maximum(table_xy / 2 - reach, 0.0)
        centre_xy = rng.uniform(-half, half)
    albedo = float(rng.uniform(0.35, 0.6))
    albedo_a, albedo_b = albedo, float(np.clip(albedo + rng.uniform(-0.05, 0.05), 0.05, 1.0))
    mot = None
    poses = [_pose_xy_yaw(centre_xy, yaw0)]
    if motion is not None:
        direction = motion.get("direction_deg")
        d = np.deg2rad(float(rng.uniform(0, 360)) if direction is None else float(direction))
        span = float(motion["span_m"])
        path = motion["path_m"]
        start = -min(span, path) / 2 if path is not None else -span / 2
        mot = _Motion(float(motion["speed_m_s"]), float(motion["angular_speed_rad_s"]),
                      np.array([np.cos(d), np.sin(d)]), span, start)
        lay = _Layout(workpiece, [], centre_xy, yaw0, np.eye(4), {}, 0, 0, mot)
        if motion["duration_s"] is not None:
            t_end = motion["duration_s"]
        else:  # an endless sequence sweeps its whole span and, turning, every yaw
            t_end = max(2 * span / max(mot.speed_m_s, 1e-9) if mot.speed_m_s else 0.0,
                        2 * np.pi / abs(mot.angular_speed_rad_s) if mot.angular_speed_rad_s else 0.0)
        t_end = min(t_end, 3600.0)
        poses = [lay.workpiece_pose(t) for t in np.linspace(0.0, t_end, 73)]
    target = np.array([centre_xy[0], centre_xy[1], 0.5 * workpiece.height()])
    if camera_to_world is not None:  # a camera mounted in the cell: it stays where it is, whatever it sees
        cam_pose, cam_info = _mounted_camera(camera_to_world, target)
    else:
        cam_pose, cam_info = _aim_camera(_rng(seed, fam_name, _STREAM_CAMERA), target, cam, workpiece, poses[0],
                                         renderer, model, distance, elevation_deg, azimuth_deg, prof=prof)
    roomy = room.around(cam_pose[:2, 3], CAMERA_WALL_CLEARANCE_M)
    if roomy is not room:
        static[0] = SceneMesh(roomy.mesh(), static[0].label, albedo=static[0].albedo, name=static[0].name)
    rng_c = _rng(seed, fam_name, _STREAM_CLUTTER)
    n_clutter = int(rng_c.integers(prof.clutter[0], prof.clutter[1] + 1)) if clutter is None else int(clutter)
    static += _place_clutter(rng_c, n_clutter, workpiece, poses, table_xy, cam_info["azimuth_deg"], centre_xy)
    cam_info["clutter"] = sum(1 for m in static if m.label >= LABEL_CLUTTER)
    return _Layout(workpiece, static, centre_xy, yaw0, cam_pose, cam_info, albedo_a, albedo_b, mot, prof.name)


# --------------------------------------------------------------------------- rendering

@functools.lru_cache(maxsize=4)
def _renderer(intrinsics: CameraIntrinsics, device: str) -> Renderer:
    return Renderer(intrinsics, device)


def _resolve(camera: str, noise: str | NoiseModel | None, systematic: SystematicBias | bool | None,
             device: str, profile: str | SceneProfile | None = None
             ) -> tuple[CameraModel, NoiseModel, SystematicBias | None, Renderer]:
    from weldseam.kernels.device import resolve_device

    cam = camera_model(camera)
    default = scene_profile(profile).noise.get(cam.noise, cam.noise)
    model = noise_model(default if noise is None else noise)
    if systematic is True:
        systematic = SystematicBias()
    elif systematic is False:
        systematic = None
    return cam, model, systematic, _renderer(cam.intrinsics, resolve_device(device))


def _shade(layout: _Layout, meshes: list[SceneMesh], out, renderer: Renderer, model: NoiseModel,
           systematic: SystematicBias | None, rng: np.random.Generator, intr: CameraIntrinsics,
           view: _StaticView | None = None) -> np.ndarray:
    if view is not None and view.albedo is not None:
        albedo, shadow, measured = view.albedo, view.shadow, view.measured
    else:
        albedo_of = np.array([m.albedo for m in meshes] + [0.5], dtype=np.float32)
        albedo = albedo_of[out.mesh_index]
        offset = needs_shadow(model)
        shadow = None
        if offset:
            shadow = renderer.shadow_mask(meshes, layout.camera_to_world, out.depth, (offset, 0.0, 0.0))
        measured = None
        if view is not None:
            view.albedo, view.shadow = albedo, shadow
            measured = view.measured
    return apply_noise(out.depth, out.normals, intr, model, rng, albedo=albedo, shadow=shadow, systematic=systematic,
                       device=renderer.device, memo=measured)


class _StaticView:
    """What a frame of a sequence shares with the last one when the workpiece has not moved
    (a static cell): the exact render, its albedo and shadow, the systematic range and the
    seams' visibility are the same; only the sensor's random errors differ. Reusing them
    cuts a live camera's frame by about a quarter on the CPU, and every frame stays exactly
    what a fresh render would give."""

    def __init__(self):
        self.pose: np.ndarray | None = None
        self.meshes = self.out = self.visibility = None
        self.albedo = self.shadow = None
        self.measured: dict = {"buffers": {}}   # apply_noise's memo; its buffers outlive a reset

    def same(self, pose: np.ndarray) -> bool:
        return self.pose is not None and np.array_equal(self.pose, pose)

    def reset(self, pose: np.ndarray, meshes: list, out) -> None:
        for a in (out.depth, out.normals, out.labels, out.mesh_index):
            a.setflags(write=False)   # shared by the frames that follow: nobody may change them
        self.pose, self.meshes, self.out = pose, meshes, out
        self.visibility = self.albedo = self.shadow = None
        self.measured = {"buffers": self.measured["buffers"]}


def _seam_visibility(renderer: Renderer, meshes: list[SceneMesh], camera_to_world: np.ndarray,
                     seams_world: list, model: NoiseModel) -> list[np.ndarray]:
    """Per seam sample: both interface edges reach the camera unblocked, the torch side faces it
    within VISIBLE_MAX_ANGLE_DEG, it projects into the image and lies within the sensor's range."""
    intr = renderer.intrinsics
    origin = camera_to_world[:3, 3]
    world_to_cam = rigid_inverse(camera_to_world)
    lo_range = float(getattr(model, "min_range_m", 0.0))
    hi_range = float(getattr(model, "max_range_m", np.inf))
    out = []
    for w in seams_world:
        n = len(w.centerline)
        # probe just outside the material so that the edge's own faces do not count as blocking
        probe = np.concatenate([w.edge_a + 5e-4 * w.torch_dir, w.edge_b + 5e-4 * w.torch_dir])
        blocked = renderer.blocked(meshes, origin, probe, tolerance=1e-3)
        clear = ~(blocked[:n] | blocked[n:])
        to_cam = origin - w.centerline
        dist = np.linalg.norm(to_cam, axis=1)
        facing = np.einsum("ij,ij->i", w.torch_dir, to_cam) / dist > np.cos(np.deg2rad(VISIBLE_MAX_ANGLE_DEG))
        c = w.centerline @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        z = c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = intr.fx * c[:, 0] / z + intr.cx
            v = intr.fy * c[:, 1] / z + intr.cy
        inside = (z > 0) & (u >= 0) & (u <= intr.width - 1) & (v >= 0) & (v <= intr.height - 1)
        in_range = (dist >= lo_range) & (dist <= hi_range)
        out.append(clear & facing & inside & in_range)
    return out


def _truth(layout: _Layout, meshes: list[SceneMesh], renderer: Renderer, t: float, *, family: str, seed: int,
           camera: str, model: NoiseModel, systematic: SystematicBias | None, stamp_ns: int, seq: int,
           labels_file: str, view: _StaticView | None = None) -> GroundTruth:
    intr = renderer.intrinsics
    cam = layout.camera_to_world
    world_to_cam = rigid_inverse(cam)
    pose = layout.workpiece_pose(t)
    seams_world = [curve.transformed(pose) for curve in layout.workpiece.seams]
    seams, depths = [], []
    if view is not None and view.visibility is not None:
        visibility = view.visibility
    else:
        visibility = _seam_visibility(renderer, meshes, cam, seams_world, model)
        if view is not None:
            view.visibility = visibility
    for w, visible in zip(seams_world, visibility):
        c = w.transformed(world_to_cam)
        z = c.centerline[:, 2]
        seams.append(SeamTruth(c.centerline, visible, c.torch_dir, c.edge_a, c.edge_b, w.gap_m, w.closed))
        depths.append(z[visible] if visible.any() else z)
    all_z = np.concatenate(depths)
    wpc = layout.workpiece
    return GroundTruth(
        family=family, seed=int(seed), camera=camera, noise=model.name, joint=wpc.joint, gap_m=wpc.gap_m,
        intrinsics=intr, camera_to_world=cam.copy(), pixel_footprint_m=float(intr.footprint(float(np.median(all_z)))),
        seams=seams, labels_file=labels_file, stamp_ns=int(stamp_ns), seq=int(seq),
        workpiece_to_world=pose, systematic=None if systematic is None else systematic.to_dict(),
        noise_params=_params(model), camera_pose=dict(layout.camera_pose), family_params=dict(wpc.params),
        description=family_spec(family).description, profile=layout.profile)


def _params(model: NoiseModel) -> dict:
    import dataclasses

    return dataclasses.asdict(model)


def _scene(layout: _Layout, renderer: Renderer, t: float, rng: np.random.Generator, *, family: str, seed: int,
           camera: str, model: NoiseModel, systematic: SystematicBias | None, stamp_ns: int, seq: int,
           labels_file: str, view: _StaticView | None = None) -> SimScene:
    intr = renderer.intrinsics
    pose = None if view is None else layout.workpiece_pose(t)
    if view is not None and view.same(pose):
        meshes, out = view.meshes, view.out
    else:
        meshes = layout.meshes(t)
        out = renderer.render(meshes, layout.camera_to_world)
        if view is not None:
            view.reset(pose, meshes, out)
    depth = _shade(layout, meshes, out, renderer, model, systematic, rng, intr, view)
    truth = _truth(layout, meshes, renderer, t, family=family, seed=seed, camera=camera, model=model,
                   systematic=systematic, stamp_ns=stamp_ns, seq=seq, labels_file=labels_file, view=view)
    frame = Frame(points=depth_to_points(depth, intr), intrinsics=intr, stamp=int(stamp_ns), seq=int(seq),
                  frame_id="camera", meta={"simulated": True, "family": family, "seed": int(seed), "camera": camera,
                                           "noise": model.name})
    return SimScene(frame, truth, out.labels, out.depth, out.normals, meshes)


def render_scene(family: str, seed: int = 0, camera: str = "kinect_v2", noise: str | NoiseModel | None = None,
                 distance: float | None = None, elevation_deg: float | None = None,
                 azimuth_deg: float | None = None, gap: float | None = None, clutter: int | None = None,
                 device: str = "cpu", systematic: SystematicBias | bool | None = None,
                 camera_to_world: np.ndarray | None = None, profile: str | None = None) -> SimScene:
    """Render one seeded scene of ``family`` as ``camera`` sees it, with sensor ``noise``.

    ``noise`` defaults to the camera's own model (``tof`` for kinect_v2,
    ``stereo`` for the OAKs); ``systematic=True`` adds the default
    :class:`SystematicBias` (or pass one). ``distance`` (m, from the workpiece
    centre), ``elevation_deg``, ``azimuth_deg``, ``gap`` (m) and ``clutter``
    (0-3 objects) override the values drawn from the seed. ``camera_to_world``
    (4 x 4) mounts the camera there instead (a cell's fixed, calibrated camera):
    no pose is drawn and nothing checks that it sees the seam. ``profile``
    (``classic``, the default, or ``wide``) picks the ranges the draws come
    from and the camera's default noise model (:mod:`weldseam.sim._profiles`).
    """
    cam, model, systematic, renderer = _resolve(camera, noise, systematic, device, profile)
    layout = _layout(family, seed, cam, renderer, model, distance=distance, elevation_deg=elevation_deg,
                     azimuth_deg=azimuth_deg, gap=gap, clutter=clutter, camera_to_world=camera_to_world,
                     profile=profile)
    return _scene(layout, renderer, 0.0, _rng(seed, family, _STREAM_NOISE), family=family, seed=seed,
                  camera=cam.name, model=model, systematic=systematic, stamp_ns=0, seq=0,
                  labels_file="scene.labels.png")


def render_sequence(family: str, seed: int = 0, n_frames: int | None = 30, fps: float = 30.0,
                    speed_mm_s: float = 30.0, angular_speed_deg_s: float = 2.0, camera: str = "kinect_v2",
                    noise: str | NoiseModel | None = None, distance: float | None = None,
                    elevation_deg: float | None = None, azimuth_deg: float | None = None,
                    gap: float | None = None, clutter: int | None = None, device: str = "cpu",
                    systematic: SystematicBias | bool | None = None, direction_deg: float | None = None,
                    span_m: float = 0.2, start_stamp_ns: int = 0, camera_to_world: np.ndarray | None = None,
                    clock: Callable[[], float] | None = None, profile: str | None = None) -> Iterator[SimScene]:
    """Frames of a workpiece moving on the table, seen by a fixed camera.

    The workpiece slides at ``speed_mm_s`` along ``direction_deg`` (drawn from
    the seed when None) and turns at ``angular_speed_deg_s``; it goes back and
    forth within ``span_m`` (a finite sequence that fits in the span moves in
    one straight line centred on the table). Frame ``i`` is stamped
    ``start_stamp_ns + i / fps`` and has ``seq = i``; each carries its own
    ground truth and independent sensor noise. ``n_frames=None`` never ends.
    ``camera_to_world`` mounts the camera as in :func:`render_scene`.
    ``clock`` (a live camera): returns the scene time in seconds of the next
    frame, called just before it is rendered (e.g. wall time since start, so
    that a slow renderer skips ahead instead of slowing the workpiece down);
    the frame is stamped ``start_stamp_ns + t`` and ``seq`` still counts frames.
    ``profile`` as in :func:`render_scene`.
    """
    if fps <= 0:
        raise InputError(f"fps {fps} must be positive")
    if n_frames is not None and n_frames < 0:
        raise InputError(f"frame count {n_frames} must not be negative")
    if not (0 <= speed_mm_s <= 1000):
        raise InputError(f"speed {speed_mm_s} mm/s is outside 0-1000 mm/s")
    cam, model, systematic, renderer = _resolve(camera, noise, systematic, device, profile)
    speed = speed_mm_s / 1000.0
    duration = None if n_frames is None else n_frames / fps
    layout = _layout(family, seed, cam, renderer, model, distance=distance, elevation_deg=elevation_deg,
                     azimuth_deg=azimuth_deg, gap=gap, clutter=clutter,
                     motion={"speed_m_s": speed, "angular_speed_rad_s": np.deg2rad(angular_speed_deg_s),
                             "direction_deg": direction_deg, "span_m": span_m,
                             "path_m": None if duration is None else speed * duration, "duration_s": duration},
                     camera_to_world=camera_to_world, profile=profile)
    i = 0
    view = _StaticView()
    while n_frames is None or i < n_frames:
        t = i / fps if clock is None else float(clock())
        stamp = int(start_stamp_ns) + int(round(t * 1e9))
        yield _scene(layout, renderer, t, _rng(seed, family, _STREAM_NOISE, i), family=family, seed=seed,
                     camera=cam.name, model=model, systematic=systematic, stamp_ns=stamp, seq=i,
                     labels_file=f"frame_{i:06d}.labels.png", view=view)
        i += 1


def save_scene(scene: SimScene, out_pcd_path: str | os.PathLike, encoding: str = "binary_compressed") -> None:
    """Write ``<stem>.pcd``, ``<stem>.gt.json`` and ``<stem>.labels.png``, each atomically.

    The label image and the ground truth go first, the cloud last, so a reader
    that sees the cloud finds its ground truth beside it.
    """
    from weldseam.cloud.pcd import write_pcd
    from weldseam.fileio import write_bytes_atomic
    from weldseam.png import encode_png

    out = os.fspath(out_pcd_path)
    if not out.lower().endswith(".pcd"):
        raise InputError("the simulated cloud is written as PCD; name the output *.pcd", out)
    gt_path, png_path = truth_paths(out)
    scene.truth.labels_file = png_path.name
    write_bytes_atomic(png_path, encode_png(scene.labels))
    scene.truth.to_json(gt_path)
    write_pcd(out, scene.frame, encoding=encoding)
