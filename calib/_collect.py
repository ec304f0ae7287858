"""Collecting calibration pairs: move the plate through the workspace, detect it, record.

:func:`plan_poses` spreads poses over a workspace box in layers (several
heights), a jittered grid per layer visited in a serpentine, each pose tilted
at random up to ``max_tilt_deg`` away from facing the camera. :func:`collect`
visits them with any :class:`weldseam.robot.Controller` and any frame source,
detects the plate, and keeps the poses whose detection passed every check
(refusals are recorded with their reason) until it has ``n`` pairs.

:class:`SimCell` is the simulated source: the simulated controller on a
virtual clock with its repeatability error, and the simulated camera
(:mod:`weldseam.calib._sim`). The pair records the *commanded* TCP position (what
the robot program knows) against the detected plate centre; the truth (where
the TCP really was, and that point in the true camera frame) rides along so
that a model can be scored against it.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from weldseam.calib._data import CalibrationData
from weldseam.calib._sim import Plate, SimCamera
from weldseam.calib._target import DetectionParams, HexagonTarget, detect_target
from weldseam.cloud import Frame
from weldseam.errors import InputError, WeldseamError


@dataclass(frozen=True)
class PosePlan:
    """Where the plate goes (robot base frame, metres, degrees).

    x_range, y_range: the workspace box's floor plan, defaults (0.30, 0.60), (-0.22, 0.25).
    z_levels: heights of the layers, default (0.08, 0.18, 0.28, 0.38): with the
        simulated camera 1.1 m above the table this spans 0.7-1.2 m of range.
    facing: a point the plate's face turns towards (roughly where the camera is).
    max_tilt_deg: random tilt of the face away from ``facing``, default 30.
    jitter: share of a grid cell each pose is moved at random, default 0.35.
    """

    x_range: tuple[float, float] = (0.30, 0.60)
    y_range: tuple[float, float] = (-0.22, 0.25)
    z_levels: tuple[float, ...] = (0.08, 0.18, 0.28, 0.38)
    facing: tuple[float, float, float] = (0.45, -0.30, 1.10)
    max_tilt_deg: float = 30.0
    jitter: float = 0.35


def plan_poses(n: int, plan: PosePlan = PosePlan(), seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` poses ``(position (3,), tool_dir (3,))``; the plate faces ``-tool_dir``."""
    if n < 1:
        raise InputError(f"number of poses must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    levels = len(plan.z_levels)
    per_level = [n // levels + (1 if i < n % levels else 0) for i in range(levels)]
    dz = (max(plan.z_levels) - min(plan.z_levels)) / max(1, levels - 1) if levels > 1 else 0.0
    poses = []
    for level, (z, m) in enumerate(zip(plan.z_levels, per_level)):
        if m == 0:
            continue
        nx = max(1, int(round(math.sqrt(m * (plan.x_range[1] - plan.x_range[0])
                                        / (plan.y_range[1] - plan.y_range[0])))))
        ny = int(math.ceil(m / nx))
        cells = [(i, j) for i in range(nx) for j in (range(ny) if i % 2 == 0 else reversed(range(ny)))]
        keep = sorted(rng.choice(len(cells), size=m, replace=False)) if len(cells) > m else range(len(cells))
        for k in keep:
            i, j = cells[k]
            fx = (i + 0.5 + plan.jitter * rng.uniform(-1, 1)) / nx
            fy = (j + 0.5 + plan.jitter * rng.uniform(-1, 1)) / ny
            p = np.array([plan.x_range[0] + fx * (plan.x_range[1] - plan.x_range[0]),
                          plan.y_range[0] + fy * (plan.y_range[1] - plan.y_range[0]),
                          z + 0.3 * dz * rng.uniform(-1, 1)])
            normal = _tilted(np.asarray(plan.facing) - p, plan.max_tilt_deg, rng)
            poses.append((p, -normal))
        if level % 2 == 1:  # serpentine between layers too
            poses[-m:] = poses[-m:][::-1]
    return poses


def _tilted(direction: np.ndarray, max_deg: float, rng: np.random.Generator) -> np.ndarray:
    d = direction / np.linalg.norm(direction)
    axis = rng.normal(size=3)
    axis -= (axis @ d) * d
    axis /= np.linalg.norm(axis)
    # uniform over the spherical cap: cos(angle) uniform in [cos(max), 1]
    angle = math.acos(1.0 - rng.uniform(0.0, 1.0) * (1.0 - math.cos(math.radians(max_deg))))
    return d * math.cos(angle) + np.cross(axis, d) * math.sin(angle)


@dataclass
class SimCell:
    """The simulated calibration cell (see the module docstring).

    camera_position / camera_look_at: the true camera pose (robot base frame, m).
    repeatability_m: the arm's ISO 9283 repeatability (mean + 3 sigma), 0.08 mm.
    settle_s: wait after each move before the frame is taken, 0.3 s.
    speed: TCP speed of the moves, 0.1 m/s; waypoint: detour for moves the arm
        cannot make in a straight line.
    """

    seed: int = 0
    camera_position: tuple[float, float, float] = (0.45, -0.30, 1.10)
    camera_look_at: tuple[float, float, float] = (0.45, 0.05, 0.20)
    target: HexagonTarget = field(default_factory=HexagonTarget)
    repeatability_m: float = 8e-5
    settle_s: float = 0.3
    speed: float = 0.1
    waypoint: tuple[float, float, float] = (0.45, 0.0, 0.35)

    def __post_init__(self) -> None:
        from weldseam.robot import open_controller
        from weldseam.sim import look_at

        self.camera_to_robot = look_at(np.asarray(self.camera_position), np.asarray(self.camera_look_at))
        self.camera = SimCamera(self.camera_to_robot, seed=self.seed)
        self.controller = open_controller("sim:virtual", repeatability_m=self.repeatability_m, seed=self.seed)
        self.controller.connect()
        self.truth: dict[str, np.ndarray] = {}

    def close(self) -> None:
        self.controller.close()

    def move(self, position: np.ndarray, tool_dir: np.ndarray) -> np.ndarray:
        """Move, wait, settle; return the position the robot program records (the commanded one).

        A straight line that the arm cannot follow is retried through a waypoint
        above the workspace centre; a fault (e.g. a joint speed limit near a
        singularity) is reset, as an operator would, and reported to the caller.
        """
        from weldseam.robot import ControllerFault, ReachabilityError

        try:
            try:
                self.controller.move_to(position, tool_dir, speed=self.speed)
            except ReachabilityError:
                self.controller.move_to(self.waypoint, None, speed=self.speed)
                self.controller.move_to(position, tool_dir, speed=self.speed)
            self.controller.wait_idle(timeout=60.0)
        except ControllerFault:
            self.controller.reset()
            raise
        self.controller.advance(self.settle_s)
        return np.asarray(position, dtype=np.float64)

    def frame(self) -> Frame:
        """Render the plate where the arm really is now; remember that as the truth."""
        state = self.controller.state()
        tip, d = np.asarray(state.position), np.asarray(state.tool_dir)
        flange_axis = self.controller.arm.frames(state.joints)["a"]
        x_axis = flange_axis - (flange_axis @ d) * d
        if np.linalg.norm(x_axis) < 1e-6:
            x_axis = np.cross(d, [1.0, 0.0, 0.0])
        x_axis /= np.linalg.norm(x_axis)
        self.truth = {"robot_xyz": tip, "camera_xyz": self.camera.to_camera(tip[None])[0]}
        return self.camera.render([Plate(tip, -d, x_axis, self.target)], stamp=int(state.stamp))

    def meta(self) -> dict[str, Any]:
        return {"camera_to_robot": self.camera_to_robot.tolist(), "camera_intrinsics": self.camera.intrinsics.to_dict(),
                "camera": self.camera.camera, "depth_noise": _describe(self.camera.noise),
                "systematic_bias": _describe(self.camera.systematic), "target": {"shape": "hexagon",
                                                                "circumradius_m": self.target.circumradius},
                "repeatability_m": self.repeatability_m, "robot_position": "commanded TCP"}


def _describe(model: Any) -> dict[str, Any] | None:
    import dataclasses

    return None if model is None else {"model": type(model).__name__, **dataclasses.asdict(model)}


@dataclass
class CollectReport:
    accepted: int = 0
    rejected: list[dict[str, Any]] = field(default_factory=list)


def collect(n: int, move: Callable[[np.ndarray, np.ndarray], np.ndarray], grab: Callable[[], Frame],
            poses: Iterator[tuple[np.ndarray, np.ndarray]], *, target: HexagonTarget = HexagonTarget(),
            detection: DetectionParams = DetectionParams(), truth: Callable[[], dict] | None = None,
            max_attempts: int | None = None, progress: Callable[[str], None] | None = None,
            device: str | None = "cpu", frames_per_pose: int = 1) -> tuple[dict[str, list], CollectReport]:
    """Visit ``poses`` until ``n`` detections pass; return the columns and a report.

    ``move(position, tool_dir)`` positions the robot and returns the robot
    position to record; ``grab()`` returns a frame; ``truth()`` (simulation) the
    true positions. Unreachable poses and refused detections are skipped.
    ``frames_per_pose`` frames are detected at each pose and their centres
    averaged (the pose is refused if any is): that averages the sensor's
    temporal noise, not the pixel quantisation of the outline, which stays.
    """
    from weldseam.robot import ControllerError

    cols: dict[str, list] = {"camera_xyz": [], "robot_xyz": [], "tool_dir": [], "quality": [],
                             "true_camera_xyz": [], "true_robot_xyz": []}
    report = CollectReport()
    attempts = 0
    limit = max_attempts or 3 * n
    for position, tool_dir in poses:
        if report.accepted >= n or attempts >= limit:
            break
        attempts += 1
        try:
            robot_xyz = move(position, tool_dir)
        except _Finish:
            break
        except _Skip:
            continue
        except ControllerError as exc:
            report.rejected.append({"robot_xyz": np.asarray(position).tolist(), "reason": f"robot: {exc}"})
            continue
        dets = [detect_target(grab(), target, detection, device=device) for _ in range(frames_per_pose)]
        refused = [d for d in dets if not d.ok]
        if refused:
            det = refused[0]
            report.rejected.append({"robot_xyz": np.asarray(robot_xyz).tolist(), "reason": det.reason})
            if progress:
                progress(f"pose {attempts}: rejected ({det.reason})")
            continue
        det = dets[0]
        centres = np.array([d.centroid for d in dets])
        cols["camera_xyz"].append(centres.mean(axis=0))
        if frames_per_pose > 1:
            det.quality["frames"] = frames_per_pose
            det.quality["centre_spread_mm"] = float(np.linalg.norm(centres - centres.mean(axis=0), axis=1).max() * 1e3)
        cols["robot_xyz"].append(robot_xyz)
        cols["tool_dir"].append(np.asarray(tool_dir))
        cols["quality"].append({k: round(float(v), 4) if isinstance(v, float) else v
                                for k, v in det.quality.items()})
        if truth is not None:
            t = truth()
            cols["true_camera_xyz"].append(t["camera_xyz"])
            cols["true_robot_xyz"].append(t["robot_xyz"])
        report.accepted += 1
        if progress:
            progress(f"pose {attempts}: {report.accepted}/{n} (range {det.quality['range_m']:.2f} m, "
                     f"tilt {det.quality['tilt_deg']:.0f} deg)")
    return cols, report


def collect_sim(n: int = 50, seed: int = 0, *, cell: SimCell | None = None, plan: PosePlan | None = None,
                progress: Callable[[str], None] | None = None, frames_per_pose: int = 1) -> CalibrationData:
    """A simulated calibration run: ``n`` accepted pairs with ground truth."""
    cell = cell or SimCell(seed=seed)
    plan = plan or PosePlan(facing=cell.camera_position)

    def poses() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        # the planned poses, then fresh ones (new seeds) while detections keep being refused
        for k in range(1000):
            yield from plan_poses(n, plan, seed * 1000 + k)

    try:
        cols, report = collect(n, cell.move, cell.frame, poses(), target=cell.target,
                               truth=lambda: cell.truth, progress=progress, frames_per_pose=frames_per_pose)
    finally:
        cell.close()
    if report.accepted < n:
        raise WeldseamError(f"only {report.accepted} of {n} poses gave a usable plate detection "
                            f"({len(report.rejected)} refused, e.g. {report.rejected[-1]['reason'] if report.rejected else '-'})")
    return CalibrationData(
        camera_xyz=np.array(cols["camera_xyz"]), robot_xyz=np.array(cols["robot_xyz"]),
        quality=tuple(cols["quality"]), tool_dir=np.array(cols["tool_dir"]),
        true_camera_xyz=np.array(cols["true_camera_xyz"]), true_robot_xyz=np.array(cols["true_robot_xyz"]),
        rejected=tuple(report.rejected), meta={"seed": seed, **cell.meta()}, source="sim",
        created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"))


def collect_jog(n: int, controller: Any, grab: Callable[[], Frame], *, target: HexagonTarget = HexagonTarget(),
                plan: PosePlan = PosePlan(), seed: int = 0, ask: Callable[[str], str] = input,
                say: Callable[[str], None] = print, frames_per_pose: int = 1) -> CalibrationData:
    """Collect with a real arm as the paper did: the operator jogs, confirms, the PC records.

    For each pose the operator is shown a suggested position (from
    :func:`plan_poses`, so the poses cover the workspace) and jogs the plate
    there with the pendant, face towards the camera and tilted a little;
    Enter records the controller's measured TCP position and the next camera
    frame, ``s`` skips, ``q`` stops early. Refused detections are explained and
    the pose can be retried.
    """
    suggestions = iter(plan_poses(3 * n, plan, seed))
    pending = next(suggestions, None)

    def move(position: np.ndarray, tool_dir: np.ndarray) -> np.ndarray:
        mm = np.round(np.asarray(position) * 1e3).astype(int).tolist()
        answer = ask(f"jog the plate to about X={mm[0]} Y={mm[1]} Z={mm[2]} mm, facing the camera, "
                     "then press Enter (s = skip, q = finish): ").strip().lower()
        if answer == "q":
            raise _Finish()
        if answer == "s":
            raise _Skip()
        return np.asarray(controller.position(), dtype=np.float64)

    def poses() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        nonlocal pending
        while pending is not None:
            yield pending
            pending = next(suggestions, None)

    controller.connect()
    try:
        cols, report = collect(n, move, grab, poses(), target=target, progress=say, max_attempts=3 * n,
                               frames_per_pose=frames_per_pose)
    finally:
        controller.close()
    if report.accepted < 4:
        raise WeldseamError(f"only {report.accepted} usable poses collected: nothing written")
    return CalibrationData(
        camera_xyz=np.array(cols["camera_xyz"]), robot_xyz=np.array(cols["robot_xyz"]),
        quality=tuple(cols["quality"]), rejected=tuple(report.rejected),
        meta={"seed": seed, "target": {"shape": "hexagon", "circumradius_m": target.circumradius,
                                       "thickness_m": target.thickness},
              "robot_position": "measured TCP (controller)"},
        source="jog", created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"))


class _Skip(Exception):
    """The operator skipped a suggested pose."""


class _Finish(Exception):
    """The operator has collected enough."""
