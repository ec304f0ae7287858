"""sim_camera: the simulator as a live depth camera, with the ground truth beside every frame.

Graph file::

    [[nodes]]
    name = "camera"
    node = "sim_camera"
    params = { family = "paper_curved", seed = 0, fps = 10, speed_mm_s = 30 }

A source node: it renders :func:`weldseam.sim.render_sequence` frames of a
workpiece sliding on the table (``speed_mm_s``; 0 = static) in front of a fixed
camera and publishes them as they are captured. The scene runs on the wall
clock: each frame shows the workpiece where it is at the instant the render
starts, and is stamped with that instant (:meth:`NodeIO.now_ns`), so a
renderer slower than ``fps`` skips ahead (fewer frames, counted as
``skipped``) instead of slowing the workpiece down or queueing frames.

Outputs

``frame`` (latest, ``weldseam/frame``)
    :func:`weldseam.graph.message.frame_to_message`: ``points`` H x W x 3 float32
    (camera frame, m, NaN = no depth), meta ``intrinsics``, ``simulated``, ``family``.
``truth`` (reliable, ``weldseam/seam_truth``), same stamp as its frame:
    ``centerline`` (N,3), ``torch_dir`` (N,3), ``edge_a`` / ``edge_b`` (N,3) m in the
    camera frame, ``visible`` (N,) bool, ``seam_index`` (N,) int32 (which seam a
    sample belongs to; fillets have two); meta ``camera_to_world`` and
    ``workpiece_to_world`` (4 x 4, the simulator's world: table top z = 0), ``gap_m``,
    ``joint``, ``closed`` (per seam), ``family``, ``seed``, ``frame_seq``.

Parameters (SI units unless the name says otherwise)

``family`` ("paper_curved"), ``seed`` (0), ``camera`` ("kinect_v2"), ``noise`` (None:
the camera's own model), ``systematic`` (true: the sensor's systematic range bias,
as in the calibration cell, so the calibration has something real to correct),
``fps`` (10; 0 = as fast as it renders), ``speed_mm_s`` (0), ``angular_speed_deg_s`` (0),
``direction_deg`` (90: along world +y, across the robot's front; None: from the seed),
``span_m`` (0.6: the workpiece goes back and forth within it, starting at one end),
``gap`` / ``clutter`` (None: from the seed), ``camera_to_world`` ("cell": the simulated
cell's calibrated mount, :mod:`weldseam.robot.sim_cell`; "auto": the simulator aims
the camera from the seed; or a 4 x 4 list), ``frames`` (0 = endless), ``loop``
(true: after ``frames`` frames the scene starts again), ``device`` ("cpu").
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO
from weldseam.graph.message import frame_to_message

TRUTH_ENCODING = "weldseam/seam_truth"


def truth_to_message(truth, stamp: int) -> Message:
    """A :class:`weldseam.sim.GroundTruth` as a graph message (seams concatenated, ``seam_index``)."""
    seams = list(truth.seams)

    def cat(name: str, width: int | None = 3, dtype=np.float64) -> np.ndarray:
        parts = [np.asarray(getattr(s, name), dtype=dtype).reshape((-1, width) if width else (-1,)) for s in seams]
        if not parts:
            return np.zeros((0, width) if width else (0,), dtype=dtype)
        return np.concatenate(parts)

    index = np.concatenate([np.full(len(s.centerline), i, dtype=np.int32) for i, s in enumerate(seams)]) \
        if seams else np.zeros(0, dtype=np.int32)
    return Message(
        TRUTH_ENCODING, stamp=stamp, frame_id="camera",
        arrays={"centerline": cat("centerline"), "torch_dir": cat("torch_dir"), "edge_a": cat("edge_a"),
                "edge_b": cat("edge_b"), "visible": cat("visible", None, bool), "seam_index": index},
        meta={"camera_to_world": np.asarray(truth.camera_to_world).tolist(),
              "workpiece_to_world": np.asarray(truth.workpiece_to_world).tolist(),
              "gap_m": float(truth.gap_m), "joint": truth.joint, "closed": [bool(s.closed) for s in seams],
              "family": truth.family, "seed": int(truth.seed), "camera": truth.camera, "noise": truth.noise,
              "frame_seq": int(truth.seq), "pixel_footprint_m": float(truth.pixel_footprint_m)})


def _camera_pose(value: Any) -> np.ndarray | None:
    if isinstance(value, str):
        if value == "cell":
            from weldseam.robot.sim_cell import camera_to_world

            return camera_to_world()
        if value == "auto":
            return None
        raise FatalNodeError(f"sim_camera: camera_to_world {value!r}: use \"cell\", \"auto\" or a 4 x 4 list")
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        pose = None
    if pose is None or pose.shape != (4, 4):
        raise FatalNodeError("sim_camera: camera_to_world must be \"cell\", \"auto\" or a 4 x 4 list")
    return pose


class SimCamera(Node):
    """See the module docstring."""

    outputs = {"frame": "latest", "truth": "reliable"}

    @classmethod
    def check_params(cls, params):
        cls(**params)        # the constructor only validates and stores; rendering starts in start()

    def __init__(self, family: str = "paper_curved", seed: int = 0, camera: str = "kinect_v2",
                 noise: str | None = None, systematic: bool = True, fps: float = 10.0, speed_mm_s: float = 0.0,
                 angular_speed_deg_s: float = 0.0, direction_deg: float | None = 90.0, span_m: float = 0.6,
                 gap: float | None = None, clutter: int | None = None, camera_to_world: Any = "cell",
                 frames: int = 0, loop: bool = True, device: str = "cpu"):
        super().__init__()
        from weldseam.sim import CAMERAS, FAMILIES, NOISE_MODELS

        if family not in FAMILIES:
            raise FatalNodeError(f"sim_camera: unknown family {family!r} (valid: {', '.join(FAMILIES)})")
        if camera not in CAMERAS:
            raise FatalNodeError(f"sim_camera: unknown camera {camera!r} (valid: {', '.join(CAMERAS)})")
        if noise is not None and noise not in NOISE_MODELS:
            raise FatalNodeError(f"sim_camera: unknown noise model {noise!r} (valid: {', '.join(NOISE_MODELS)})")
        for name, v, lo, hi in (("fps", fps, 0.0, 1000.0), ("speed_mm_s", speed_mm_s, 0.0, 1000.0),
                                ("span_m", span_m, 0.0, 2.0)):
            if not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise FatalNodeError(f"sim_camera: {name} {v!r} is outside {lo:g}-{hi:g}")
        if not isinstance(frames, int) or frames < 0:
            raise FatalNodeError(f"sim_camera: frames {frames!r} must be a whole number >= 0 (0 = endless)")
        if not isinstance(seed, int):
            raise FatalNodeError(f"sim_camera: seed {seed!r} must be a whole number")
        self.options = dict(family=family, seed=int(seed), camera=camera, noise=noise, systematic=bool(systematic),
                            speed_mm_s=float(speed_mm_s), angular_speed_deg_s=float(angular_speed_deg_s),
                            direction_deg=None if direction_deg is None else float(direction_deg),
                            span_m=float(span_m), gap=gap, clutter=clutter, device=device,
                            camera_to_world=_camera_pose(camera_to_world))
        self.fps = float(fps)
        self.frames = int(frames)
        self.loop = bool(loop)
        self.rendered = 0
        self.skipped = 0
        self._render_ms: list[float] = []

    def _sequence(self, io: NodeIO):
        """An endless (or ``frames`` long) sequence whose scene time is wall time since its first frame."""
        from weldseam.sim import render_sequence

        t0: list[int] = []

        def clock() -> float:
            now = io.now_ns()
            if not t0:
                t0.append(now)
            return (now - t0[0]) / 1e9

        # start_stamp_ns is only known at the first frame: stamps are set from the clock below
        return render_sequence(n_frames=self.frames or None, fps=self.fps or 30.0, clock=clock, **self.options), t0

    def run(self, io: NodeIO) -> None:
        from weldseam.errors import InputError

        period = 1.0 / self.fps if self.fps > 0 else 0.0
        try:
            frames, t0 = self._sequence(io)
        except InputError as exc:
            raise FatalNodeError(f"sim_camera: {exc}") from None
        next_t = time.monotonic()
        while not io.stopping:
            started = time.monotonic()
            try:
                scene = next(frames)
            except StopIteration:
                if not self.loop:
                    break
                frames, t0 = self._sequence(io)
                continue
            except InputError as exc:
                raise FatalNodeError(f"sim_camera: {exc}") from None
            stamp = t0[0] + int(scene.frame.stamp)     # render_sequence stamps t since the first frame
            self._render_ms.append((time.monotonic() - started) * 1000)
            io.send("truth", truth_to_message(scene.truth, stamp))
            msg = frame_to_message(scene.frame)
            msg.stamp = stamp
            msg.meta.update({"simulated": True, "family": self.options["family"], "frame_seq": int(scene.frame.seq)})
            io.send("frame", msg)
            self.rendered += 1
            now = time.monotonic()
            if period:
                next_t += period
                if next_t < now:     # behind: skip the missed slots, never queue them
                    missed = int((now - next_t) / period) + 1
                    self.skipped += missed
                    next_t += missed * period
            io.report(sim_camera=self._figures())
            if period and io.wait(max(0.0, next_t - time.monotonic())):
                break
        while not io.stopping and not io.wait(3600):   # a finished source idles until stopped
            pass

    def _figures(self) -> dict[str, Any]:
        del self._render_ms[:-200]
        ms = self._render_ms
        return {"rendered": self.rendered, "skipped": self.skipped, "fps_target": self.fps,
                "render_ms_p50": round(float(np.median(ms)), 1) if ms else None}
