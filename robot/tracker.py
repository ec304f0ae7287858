"""Seam tracing and tracking on any :class:`Controller`: the robot node's logic, without the graph.

:class:`SeamTracker` takes seam paths in robot coordinates (``on_seam``),
commands (``on_command``: stop / resume / home / start) and is ticked by its
owner (``tick``, 50-200 Hz). It makes one trace per seam:

    approach  a point ``approach`` m above the seam start along the torch axis (rapid speed)
    descend   to the seam start (``approach_speed``), at rest
    trace     the seam resampled every ``segment`` m, blended moves at ``speed`` relative to the work
    retreat   ``retreat`` m back along the torch axis, at rest

Tracking (``mode="track"``): every new seam re-targets the rest of the trace.
Paths are matched by arc length s from the seam start. The workpiece motion is
estimated from successive seams, X_i = X_{i-1} + shift(P_{i-1} -> P_i) (:func:`seam_shift`),
velocity v = the Theil-Sen slope of X over the last ``velocity_window`` seams (per axis, the
median of the slopes between every pair of them: one wrong seam among six cannot set it),
and each target is placed where its seam point will be when the torch gets
there: Q(s) = P_latest(s) + v (t(s) - t_capture), with t(s) counted from when
the torch will reach the last move already in the controller (the buffered
path's remaining length over its speeds) plus (s - s_sent) / speed. That is the
latency compensation: the capture stamp, not the arrival time, anchors it.
The controller gets moves only ``horizon`` s ahead, so a re-target changes the
motion within that time.

Safety, always on: every target is checked against the ``workspace`` box, the
path speed against ``max_speed`` and the path's implied acceleration against
``max_accel``; a violation refuses the whole plan (or stops a running trace)
with a fault, nothing is clipped. While tracking, one implausible seam does not stop the
cell: a seam whose shift from the last one implies a workpiece faster than
``max_work_speed``, or whose re-planned trace (or new trace, or continuation after a
hold) fails the check, is refused like a bad input and the tracker waits for the next
one (a seam that keeps failing holds the arm at ``seam_timeout``). Seams whose ``frame_id`` is not the robot
base or whose calibration is marked invalid are refused. In tracking mode a
seam stream that goes quiet for ``seam_timeout`` s, or a seam source reported
dead (``on_source_lost``), stops the arm and *holds* it (phase "held"): nothing
moves until a fresh seam arrives (captured after the last one used), which
continues the trace from the arc length reached when it stopped. A controller that
does not answer for ``controller_timeout`` s stops the trace. ``stop`` always
works; after any fault only ``resume`` (or ``home``) moves the arm again.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from weldseam.robot.controller import (
    Controller,
    ControllerDisconnected,
    ControllerError,
    ControllerFault,
    ReachabilityError,
    Target,
)
from weldseam.robot.workspace import DEFAULT_WORKSPACE

__all__ = ["SafetyError", "SeamTracker", "TrackerParams", "resample_path", "seam_shift"]

ROBOT_FRAME = "robot_base"


class SafetyError(ControllerError):
    """A plan or target violates the configured workspace or motion limits."""


#: allowed values of the numeric parameters (SI units); docs/robot.md lists them
_RANGES = {
    "speed": (1e-4, 0.5), "rapid_speed": (1e-4, 0.5), "approach_speed": (1e-4, 0.5), "max_speed": (1e-4, 0.5),
    "max_accel": (0.01, 20.0), "approach": (0.0, 0.3), "retreat": (0.0, 0.3), "segment": (1e-4, 0.05),
    "horizon": (0.01, 10.0), "velocity_window": (2, 100), "smooth": (0.0, 0.1), "max_work_speed": (1e-3, 2.0),
    "seam_timeout": (0.01, 30.0), "seam_periods": (1.5, 100.0), "controller_timeout": (0.01, 30.0),
}


@dataclass(frozen=True)
class TrackerParams:
    """Parameters of a trace (SI units; defaults in brackets).

    speed: torch travel speed along the seam relative to the workpiece, m/s [0.010].
    mode: "trace" (one trace of a static seam) or "track" (re-target on every seam) ["trace"].
    approach / retreat: distance above the seam start / end along the torch axis, m [0.03].
    rapid_speed: approach and retreat speed, m/s [0.10]; approach_speed: descent, m/s [0.02].
    segment: spacing of the trace targets, m [0.001] (raised to 8 controller periods of travel).
    horizon: motion time kept in the controller ahead of the torch, s [0.3].
    predict: compensate the workpiece motion between capture and arrival [True].
    velocity_window: seams used for the velocity estimate [6].
    max_work_speed: the fastest workpiece motion tracking believes, m/s [0.2]: a seam whose
    shift from the previous one implies more is a wrong measurement (refused while a trace
    runs; before one, it starts the velocity estimate afresh: a new part may have been placed).
    smooth: moving-average window along the path before resampling, m [0.004] (0: off).
    seam_timeout: tracking watchdog, s [0.3]: the newest seam may be this old at most;
    seam_periods: ... or this many times the measured seam period (the median interval between
    the capture stamps of the last 16 seams), whichever is shorter [3.0]; controller_timeout: s [0.5].
    workspace_lo / workspace_hi: the allowed box for every target, m.
    max_speed: fastest tip speed of any move, m/s [0.25]; max_accel: m/s^2 [2.0].
    tool_dir: torch axis when the seam carries none [(0, 0, -1)].
    home: tip position of the home pose [None: the controller's start pose].
    auto_start: trace the first valid seam without a "start" command [True].
    repeat: once a trace is done, trace the next valid seam again without a "start" command
    (endurance runs, demos) [False].
    """

    speed: float = 0.010
    mode: str = "trace"
    approach: float = 0.03
    retreat: float = 0.03
    rapid_speed: float = 0.10
    approach_speed: float = 0.02
    segment: float = 0.001
    horizon: float = 0.3
    predict: bool = True
    velocity_window: int = 6
    max_work_speed: float = 0.2
    smooth: float = 0.004
    seam_timeout: float = 0.3
    seam_periods: float = 3.0
    controller_timeout: float = 0.5
    workspace_lo: tuple[float, float, float] = DEFAULT_WORKSPACE.lo
    workspace_hi: tuple[float, float, float] = DEFAULT_WORKSPACE.hi
    max_speed: float = 0.25
    max_accel: float = 2.0
    tool_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    home: tuple[float, float, float] | None = None
    auto_start: bool = True
    repeat: bool = False

    def __post_init__(self):
        if self.mode not in ("trace", "track"):
            raise ValueError(f"mode must be trace or track, not {self.mode!r}")
        for name in ("speed", "rapid_speed", "approach_speed", "segment", "horizon", "seam_timeout",
                     "controller_timeout", "max_speed", "max_accel"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        for name, (lo, hi) in _RANGES.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise ValueError(f"{name} = {v!r} is outside its range {lo:g}..{hi:g}")
        if max(self.speed, self.rapid_speed, self.approach_speed) > self.max_speed:
            raise ValueError("speed, rapid_speed and approach_speed must not exceed max_speed")
        if np.any(np.asarray(self.workspace_lo) >= np.asarray(self.workspace_hi)):
            raise ValueError("workspace_lo must be below workspace_hi on every axis")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrackerParams":
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown robot parameter(s): {', '.join(unknown)}")
        conv = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**conv)


def resample_path(path: np.ndarray, step: float, smooth: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Polyline (K,3) -> points every ``step`` m along it (M,3) and their arc lengths (M,).

    ``smooth`` > 0 first averages the points over that arc-length window (the ends
    mirrored, so end points stay put), which removes the extraction's sub-millimetre
    jitter without cutting the corners of a smooth seam; the arc length is measured
    on the smoothed path, so noise does not stretch it.
    """
    p = np.asarray(path, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    p = p[np.concatenate([[True], seg > 1e-9])]
    if len(p) < 2:
        raise ValueError("path has fewer than two distinct points")
    s = _arc_length(p)
    if smooth > 0 and len(p) > 3:
        ds = 0.5 * step
        n_fine = max(4, int(math.ceil(s[-1] / ds)) + 1)
        s_fine = np.linspace(0.0, s[-1], n_fine)
        fine = np.stack([np.interp(s_fine, s, p[:, i]) for i in range(3)], axis=1)
        half = max(1, int(round(0.5 * smooth / (s[-1] / (n_fine - 1)))))
        half = min(half, n_fine - 2)
        kernel = np.ones(2 * half + 1) / (2 * half + 1)
        padded = np.concatenate([2 * fine[:1] - fine[half:0:-1], fine, 2 * fine[-1:] - fine[-2:-half - 2:-1]])
        p = np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(3)], axis=1)
        s = _arc_length(p)
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    s_out = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(s_out, s, p[:, i]) for i in range(3)], axis=1), s_out


def _arc_length(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _closest_on_polyline(x: np.ndarray, poly: np.ndarray):
    """For points x (M,3): closest points on the polyline (M,3), unit tangents there (M,3),
    and whether the closest point is an interior one (M,) (not clamped to an end).

    Every point against every segment, one (M, S) array per coordinate instead of
    (M, S, 3) temporaries (two 300-point seams took 20-70 ms a shift that way, at every
    seam the robot receives), with the same arithmetic in the same order: a foot on a
    shared vertex, where two segments tie, picks the same segment and tangent."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    rel = [x[:, c, None] - a[None, :, c] for c in range(3)]             # x - a, per coordinate (M, S)
    u = (rel[0] * ab[:, 0] + rel[1] * ab[:, 1] + rel[2] * ab[:, 2]) / L2
    uc = np.clip(u, 0.0, 1.0)
    d2 = sum((a[None, :, c] + uc * ab[:, c] - x[:, c, None]) ** 2 for c in range(3))
    k = np.argmin(d2, axis=1)
    idx = np.arange(len(x))
    tang = ab[k] / np.sqrt(L2[k])[:, None]
    interior = ~(((k == 0) & (u[idx, k] <= 0.0)) | ((k == len(ab) - 1) & (u[idx, k] >= 1.0)))
    return a[k] + uc[idx, k][:, None] * ab[k], tang, interior


def seam_shift(prev: np.ndarray, new: np.ndarray, iterations: int = 3, max_points: int = 64) -> np.ndarray:
    """Translation (3,) that carries seam ``prev`` (N,3) onto seam ``new`` (M,3), m.

    Point-to-line ICP, translation only: T = argmin sum_i |(I - t_i t_i^T)(x_i - y_i - T)|^2
    + w |T - T_arc|^2, with y_i the closest point of ``prev`` to x_i - T and t_i its
    tangent. The components across the seam come from the fit; along a straight
    seam the fit has no information, so the weak prior T_arc (the mean difference of
    points matched by arc length, i.e. the ends) fills that in. The fit runs on at most
    ``max_points`` of the new seam's samples, evenly spaced (a translation needs no more,
    and the robot computes this on every seam it receives); the prior keeps its weight
    per sample.
    """
    prev = np.asarray(prev, dtype=np.float64)
    new = np.asarray(new, dtype=np.float64)
    n = min(len(prev), len(new))
    t_arc = np.mean(new[:n] - prev[:n], axis=0)
    T = t_arc.copy()
    new = new[::-(-len(new) // max_points)] if len(new) > max_points else new
    w = 0.02 * len(new)
    eye = np.eye(3)
    for _ in range(iterations):
        y, tang, interior = _closest_on_polyline(new - T, prev)
        if interior.sum() < 3:
            break
        x, y, tang = new[interior], y[interior], tang[interior]
        P = eye[None] - tang[:, :, None] * tang[:, None, :]
        A = P.sum(axis=0) + w * eye
        rhs = np.einsum("mij,mj->i", P, x - y) + w * t_arc
        T = np.linalg.solve(A, rhs)
    return T


@dataclass
class _Seam:
    stamp_s: float
    points: np.ndarray      # (M,3) every `step` m
    s: np.ndarray           # (M,)
    dirs: np.ndarray        # (M,3) torch axis
    length: float
    stamp_ns: int
    meta: dict = field(default_factory=dict)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        p = np.stack([np.interp(s, self.s, self.points[:, i]) for i in range(3)], axis=-1)
        d = np.stack([np.interp(s, self.s, self.dirs[:, i]) for i in range(3)], axis=-1)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return p, d


@dataclass
class _Planned:
    target: Target
    s: float | None          # arc length on the seam (None: approach/retreat moves)
    t: float                 # planned arrival, s (wall clock)
    phase: str


class SeamTracker:
    """See the module docstring. ``clock`` returns wall-clock seconds (the clock of capture stamps)."""

    def __init__(self, controller: Controller, params: TrackerParams = TrackerParams(), clock=None):
        self.ctrl = controller
        self.p = params
        self.clock = clock or (lambda: time.time_ns() * 1e-9)
        self.phase = "idle"
        self.fault: str | None = None
        self.seams_used = 0
        self.seams_refused = 0
        self.retargets = 0
        self.traces_done = 0
        self.commands: list[dict] = []          # plan hand-overs since the last drain (for the graph)
        self._seam: _Seam | None = None
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=max(2, params.velocity_window))
        self._velocity = np.zeros(3)
        self._last_seam_s = -math.inf
        self._seam_stamps: deque[float] = deque(maxlen=17)
        self._last_ctrl_ok = self.clock()
        self._sent: list[_Planned] = []          # sent moves of the current trace, in seq order
        self._sent_seqs: list[int] = []
        self._pending: list[_Planned] = []
        self._s_sent = 0.0
        self._armed = params.auto_start
        self._anchored = False
        self.last_note = ""
        self._state = None
        self._home: np.ndarray | None = None if params.home is None else np.asarray(params.home, float)
        self._trace_seam_stamp = 0
        self.holds = 0
        self.held_at = 0.0                       # clock time of the last hold (the stop sent)
        self._held_phase: str | None = None      # the phase a hold interrupted
        self._held_s: float | None = None        # arc length done when it stopped
        self._held_after_ns = 0                  # only a seam captured after this ends the hold
        self._resume_pending = False             # a fresh seam came while the arm was still decelerating

    # ------------------------------------------------------------ inputs
    def on_seam(self, path, torch_dir=None, stamp_ns: int = 0, frame_id: str = ROBOT_FRAME,
                meta: dict | None = None) -> bool:
        """A seam result in robot coordinates; returns True when it was used."""
        meta = dict(meta or {})
        reason = self._refusal(path, frame_id, meta)
        if reason:
            self.seams_refused += 1
            self._note(reason)
            return False
        now = self.clock()
        if self.phase == "held" and int(stamp_ns) <= self._held_after_ns:
            self._note("seam captured before the hold: still holding")
            return False
        path = np.asarray(path, dtype=np.float64)
        # what a seam whose plan fails the safety check must not leave behind (see below)
        before = (self._seam, list(self._history), self._velocity.copy(), self._last_seam_s,
                  list(self._seam_stamps), self.seams_used)
        step = self.p.segment
        pts, s = resample_path(path, step, self.p.smooth)
        if torch_dir is not None and len(torch_dir) == len(path):
            td = np.asarray(torch_dir, dtype=np.float64)
            s_in = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
            dirs = np.stack([np.interp(s * s_in[-1] / s[-1], s_in, td[:, i]) for i in range(3)], axis=1)
        else:
            dirs = np.tile(np.asarray(self.p.tool_dir, dtype=np.float64), (len(pts), 1))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        seam = _Seam(stamp_ns * 1e-9 if stamp_ns else now, pts, s, dirs, float(s[-1]), int(stamp_ns), meta)
        implausible = self._update_velocity(seam)
        if implausible:
            self._refuse_after_all(before, implausible)
            return False
        self._seam = seam
        self._last_seam_s = now
        # the seam period from capture stamps, not arrival times: a loaded host delivers seams in
        # bursts, and the median of burst intervals would make the timeout far too tight
        if not self._seam_stamps or seam.stamp_s > self._seam_stamps[-1]:
            self._seam_stamps.append(seam.stamp_s)
        self.seams_used += 1
        ready = self.p.mode == "trace" or not self.p.predict or len(self._history) >= 3
        if self.phase == "held":
            # resume from rest only: a fresh seam while the arm still decelerates waits for tick()
            self._resume_pending = True
            st = self._state
            if st is None or not st.moving:
                self._resume_from_hold(now)
        elif self.phase == "idle" and self._armed and self.fault is None and ready:
            refused = self._start_trace(now)
            if refused:
                self._refuse_after_all(before, f"a trace on it fails the safety check ({refused}): "
                                               "waiting for the next seam")
                return False
        elif self.phase in ("descend", "trace") and self.p.mode == "track":
            refused = self._replan(now)
            if isinstance(refused, str):
                self._refuse_after_all(before, f"its re-planned trace fails the safety check ({refused})")
                return False
            if refused:
                self.retargets += 1
                self._handover(seam.stamp_ns, "retarget")
        return True

    def _refuse_after_all(self, before: tuple, reason: str) -> None:
        """Undo a tracking seam that turned out implausible once used.

        One wrong seam (a wrong measurement, or a velocity it implies that would carry the plan
        out of the box) must not stop the cell for an operator: it is refused like a bad input,
        the checked plan goes on, and it does not count as fresh, so that seams which keep
        failing hold the arm at seam_timeout."""
        self._seam, history, self._velocity, self._last_seam_s, stamps, self.seams_used = before
        self._history.clear()
        self._history.extend(history)
        self._seam_stamps.clear()
        self._seam_stamps.extend(stamps)
        self.seams_refused += 1
        self._note(reason)

    def _refusal(self, path, frame_id: str, meta: dict) -> str | None:
        if frame_id != ROBOT_FRAME:
            return f"seam in frame {frame_id!r}, not {ROBOT_FRAME!r}: no motion without a calibration"
        calib = meta.get("calibration")
        if isinstance(calib, dict) and calib.get("valid") is False:
            return "seam transformed with a calibration marked invalid"
        if meta.get("status", "ok") != "ok":
            return None if meta.get("status") == "no_seam" else f"seam status {meta.get('status')!r}"
        p = np.asarray(path)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2 or not np.all(np.isfinite(p)):
            return "seam path is not a finite (K>=2, 3) array"
        return None

    def on_source_lost(self, reason: str) -> None:
        """The seam source is gone (its node reported dead): hold now rather than at the timeout."""
        if self.p.mode == "track" and self.phase in ("approach", "descend", "trace"):
            self._hold(reason)

    def on_command(self, command: str) -> None:
        """stop | resume | home | start."""
        cmd = str(command).strip().lower()
        if cmd == "stop":
            self._halt("stop commanded")
        elif cmd in ("resume", "start"):
            self._clear_fault()
            self._armed = True
            if cmd == "start" and self.phase == "idle" and self._seam is not None:
                refused = self._start_trace(self.clock())
                if refused:
                    self._note(f"a trace on the newest seam fails the safety check ({refused}): "
                               "waiting for the next seam")
        elif cmd == "home":
            self._clear_fault()
            self._go_home()
        else:
            self._note(f"unknown command {command!r} (use stop, resume, home, start)")

    def seam_timeout(self) -> float:
        """How old the newest seam may get while tracking: ``seam_timeout``, or ``seam_periods``
        times the seam period (the median interval between the capture stamps of the last
        seams, once there are 4 intervals), if shorter."""
        t = self._seam_stamps
        if len(t) < 5:
            return self.p.seam_timeout
        period = float(np.median(np.diff(np.asarray(t))))
        return min(self.p.seam_timeout, self.p.seam_periods * period)

    # ------------------------------------------------------------ planning
    def _update_velocity(self, seam: _Seam) -> str | None:
        """Add ``seam`` to the motion history and refit the velocity; returns why the seam is
        implausible while a trace runs (its shift implies more than ``max_work_speed``), else None."""
        if not self._history or not self._predicting():
            self._restart_history(seam)
            return None
        # shifts from the seam of the newest history entry, not from the newest seam: one that
        # arrives out of capture order must not leave its offset in every later position
        last_t, last_x, prev_points = self._history[-1]
        if seam.stamp_s <= last_t:
            return None
        shift = seam_shift(prev_points, seam.points)
        speed = float(np.linalg.norm(shift)) / (seam.stamp_s - last_t)
        if speed > self.p.max_work_speed:
            if self.phase in ("idle", "stopped", "homing"):
                self._restart_history(seam)      # nothing traces it: perhaps a new part, start afresh
                return None
            return (f"its shift from the last seam ({np.linalg.norm(shift) * 1000:.1f} mm) implies a "
                    f"workpiece at {speed * 1000:.0f} mm/s, above max_work_speed "
                    f"{self.p.max_work_speed * 1000:.0f} mm/s")
        self._history.append((seam.stamp_s, last_x + shift, seam.points))
        t = np.array([h[0] for h in self._history])
        x = np.array([h[1] for h in self._history])
        i, j = np.triu_indices(len(t), 1)
        dt = t[j] - t[i]
        ok = dt > 0
        if ok.any():
            self._velocity = np.median((x[j] - x[i])[ok] / dt[ok, None], axis=0)
        return None

    def _restart_history(self, seam: _Seam) -> None:
        self._history.clear()
        self._history.append((seam.stamp_s, np.zeros(3), seam.points))
        self._velocity = np.zeros(3)

    def _predicting(self) -> bool:
        return self.p.predict and self.p.mode == "track"

    def _predict(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        seam = self._seam
        p, d = seam.at(s)
        if self._predicting():
            p = p + np.outer(np.asarray(t) - seam.stamp_s, self._velocity).reshape(p.shape)
        return p, d

    def _start_trace(self, now: float) -> str | None:
        """Plan and start a trace of the current seam. Returns why not, where a tracking trace
        is refused rather than stopped (its plan fails the safety check: the next seam may not)."""
        seam = self._seam
        try:
            st = self.ctrl.state()
        except ControllerError as exc:
            self._fail(f"controller: {exc}")
            return None
        if st.fault:
            self._fail(f"controller faulted: {st.fault}")
            return None
        p0, d0 = self._predict(np.array([0.0]), np.array([now]))
        t_app = now + float(np.linalg.norm(p0[0] - self.p.approach * d0[0] - st.position)) / self.p.rapid_speed + 0.2
        p_app, d_app = self._predict(np.array([0.0]), np.array([t_app]))
        approach = _Planned(Target(p_app[0] - self.p.approach * d_app[0], d_app[0], self.p.rapid_speed), None,
                            t_app, "approach")
        # the whole trace as it is planned now is checked before the first move, so a seam that
        # leaves the workspace (or needs more than the limits allow) is refused before the arm moves
        rest = self._trace_plan(None, t_app, approach.target.position)
        try:
            self._check([approach] + rest, st.position)
        except SafetyError as exc:
            if self.p.mode == "track":
                return str(exc)
            self._fail(str(exc))
            return None
        self._sent, self._sent_seqs = [], []
        self._pending = [approach]
        self._s_sent = 0.0
        self._anchored = False
        self._trace_seam_stamp = seam.stamp_ns
        self.phase = "approach"
        self._handover(seam.stamp_ns, "plan")
        return None

    def _trace_plan(self, s_from: float | None, t_from: float, p_from: np.ndarray) -> list[_Planned]:
        """Moves from ``p_from`` (reached at ``t_from``) along the seam to its end, then the retreat.

        ``s_from`` None: start with the descent to the seam start (blended into the trace
        when tracking: stopping on a moving seam means falling behind it); else continue
        after arc length ``s_from``.
        """
        seam = self._seam
        p_from = np.asarray(p_from, dtype=np.float64)
        plan: list[_Planned] = []
        if s_from is None:
            t_down = t_from + self.p.approach / self.p.approach_speed
            p_down, d_down = self._predict(np.array([0.0]), np.array([t_down]))
            dist = float(np.linalg.norm(p_down[0] - p_from))
            speed = min(max(dist / (t_down - t_from), 1e-4), 0.8 * self.p.max_speed)
            plan.append(_Planned(Target(p_down[0], d_down[0], speed, blend=self.p.mode == "track"), 0.0, t_down,
                                 "descend"))
            s_from, t_from, p_from = 0.0, t_down, p_down[0]
        step = max(self.p.segment, 8.0 * self.p.speed / getattr(self.ctrl, "rate_hz", 250.0))
        n = int(math.floor((seam.length - s_from) / step + 1e-9))
        s = s_from + step * np.arange(1, max(0, n) + 1)
        if len(s) == 0 or seam.length - s[-1] > 1e-6:
            s = np.append(s, seam.length)
        # a newer seam may end before the arc length already sent (end-point jitter): then
        # the trace ends at its end point, now, rather than running back along it
        t = t_from + np.maximum(s - s_from, 0.0) / self.p.speed
        pts, dirs = self._predict(s, t)
        # the first move may have to catch up with a seam that moved on (a replan after a wait):
        # give it the time it needs at no more than rapid_speed, and shift the rest of the trace
        nominal = float(s[0] - s_from) / self.p.speed
        for _ in range(3):
            need = float(np.linalg.norm(pts[0] - p_from)) / min(self.p.rapid_speed, 0.8 * self.p.max_speed)
            if need <= (t[0] - t_from) * 1.0001:
                break
            t = t + (max(need, nominal) - (t[0] - t_from))
            pts, dirs = self._predict(s, t)
        prev_p, prev_t = p_from, t_from
        for k in range(len(s)):
            dist = float(np.linalg.norm(pts[k] - prev_p))
            speed = max(dist / max(t[k] - prev_t, 1e-6), 1e-4)
            plan.append(_Planned(Target(pts[k], dirs[k], speed, blend=k < len(s) - 1), float(s[k]), float(t[k]),
                                 "trace"))
            prev_p, prev_t = pts[k], t[k]
        end_d = dirs[-1]
        t_ret = t[-1] + self.p.retreat / self.p.rapid_speed + 0.1
        plan.append(_Planned(Target(pts[-1] - self.p.retreat * end_d, end_d, self.p.rapid_speed), None, t_ret,
                             "retreat"))
        return plan

    def _check(self, plan: list[_Planned], start: np.ndarray) -> None:
        lo, hi = np.asarray(self.p.workspace_lo), np.asarray(self.p.workspace_hi)
        prev_v, prev_dt, prev_p = None, 0.0, np.asarray(start)
        for item in plan:
            x = item.target.position
            if np.any(x < lo) or np.any(x > hi):
                raise SafetyError(f"{item.phase} target {np.round(x, 4).tolist()} m outside the workspace box "
                                  f"{list(self.p.workspace_lo)}..{list(self.p.workspace_hi)}")
            if item.target.speed > self.p.max_speed * (1 + 1e-9):
                raise SafetyError(f"{item.phase} move at {item.target.speed * 1000:.0f} mm/s exceeds max_speed "
                                  f"{self.p.max_speed * 1000:.0f} mm/s")
            seg = x - prev_p
            n = float(np.linalg.norm(seg))
            if item.phase == "trace" and n > 2e-4:          # shorter moves carry no reliable direction
                v = seg / n * item.target.speed
                dt = n / item.target.speed
                if prev_v is not None:
                    acc = float(np.linalg.norm(v - prev_v)) / (0.5 * (dt + prev_dt))
                    if acc > self.p.max_accel:
                        raise SafetyError(f"trace needs {acc:.1f} m/s^2 near {np.round(x, 4).tolist()}, "
                                          f"above max_accel {self.p.max_accel} m/s^2")
                prev_v, prev_dt = v, dt
            prev_p = x

    def _replan(self, now: float) -> bool | str:
        """Replace the not-yet-sent rest of the trace with one planned on the newest seam,
        timed from when the torch reaches the last move already in the controller. True when
        replanned, False when there is nothing to replan, the safety check's message when
        the new plan fails it (the current plan is kept)."""
        if not self._sent or self._sent[-1].s is None:
            return False
        last = self._sent[-1]
        t_from = self._arrival_of_last_sent(now)
        plan = self._trace_plan(self._s_sent, t_from, last.target.position)
        try:
            self._check(plan, last.target.position)
        except SafetyError as exc:
            return str(exc)
        self._pending = plan
        return True

    def _arrival_of_last_sent(self, now: float) -> float:
        """When the torch reaches the last move already in the controller (from its state)."""
        st = self._state
        if st is None or not self._sent_seqs:
            return now
        remaining = 0.0
        pos = st.position
        for seq, item in zip(self._sent_seqs, self._sent):
            if seq <= st.seq_done:
                continue
            remaining += float(np.linalg.norm(item.target.position - pos)) / item.target.speed
            pos = item.target.position
        return now + remaining

    def _handover(self, stamp_ns: int, kind: str) -> None:
        nxt = [p.target.position for p in self._pending[:64]]
        self.commands.append({"stamp_ns": int(stamp_ns), "handover_ns": int(self.clock() * 1e9), "kind": kind,
                              "phase": self.phase, "targets": np.array(nxt).reshape(-1, 3)})

    def drain_commands(self) -> list[dict]:
        out, self.commands = self.commands, []
        return out

    # ------------------------------------------------------------ running
    def tick(self) -> None:
        now = self.clock()
        try:
            self._state = st = self.ctrl.state()
            self._last_ctrl_ok = now
        except ControllerDisconnected as exc:
            if self.phase not in ("idle", "stopped", "held") and now - self._last_ctrl_ok > self.p.controller_timeout:
                self._fail(f"controller not answering for {now - self._last_ctrl_ok:.2f} s: {exc}")
            elif self.phase not in ("idle", "stopped", "held"):
                pass
            return
        if st.fault and self.phase not in ("idle", "stopped", "held"):
            self._fail(f"controller fault: {st.fault}")
            return
        if self.phase in ("approach", "descend", "trace", "retreat"):
            if (self.p.mode == "track" and self.phase in ("approach", "descend", "trace")
                    and now - self._last_seam_s > self.seam_timeout()):
                self._hold(f"no fresh seam for {now - self._last_seam_s:.3f} s "
                           f"(timeout {self.seam_timeout():.3f} s)")
                return
            self._feed(now, st)
        elif self.phase == "held" and self._resume_pending and not st.moving:
            self._resume_from_hold(now)
        elif self.phase == "homing" and st.seq_done >= (self._sent_seqs[-1] if self._sent_seqs else 0):
            self.phase = "idle"

    def _feed(self, now: float, st) -> None:
        # phase follows the move being executed
        active = next((item for seq, item in zip(self._sent_seqs, self._sent) if seq > st.seq_done), None)
        if active is not None:
            self.phase = "trace" if active.phase == "trace" else active.phase
        if not self._anchored and self._sent_seqs and st.seq_done >= self._sent_seqs[0]:
            # above the seam start: plan descent and trace from now on the newest seam
            self._anchored = True
            plan = self._trace_plan(None, now, self._sent[0].target.position)
            try:
                self._check(plan, st.position)
            except SafetyError as exc:
                self._halt(str(exc))
                return
            self._pending = plan
            self.phase = "descend"
        while self._pending:
            item = self._pending[0]
            if item.phase == "trace" and self._sent and item.t - now > self.p.horizon:
                break
            if self.ctrl.free_slots() <= 0:
                break
            try:
                seq = self.ctrl.move_to(item.target.position, item.target.tool_dir, item.target.speed,
                                        blend=item.target.blend, timeout=0)
            except ReachabilityError as exc:
                self._halt(f"controller refused a {item.phase} move: {exc}")
                return
            except (ControllerError, TimeoutError) as exc:
                self._fail(f"controller: {exc}")
                return
            self._pending.pop(0)
            self._sent.append(item)
            self._sent_seqs.append(seq)
            if item.s is not None:
                self._s_sent = item.s
        if not self._pending and self._sent_seqs and st.seq_done >= self._sent_seqs[-1]:
            self.phase = "idle"
            self.traces_done += 1
            self._armed = self.p.repeat   # one trace per start (a static seam keeps arriving)

    def _go_home(self) -> None:
        if self._home is None:
            from weldseam.robot.sim import SimController

            if isinstance(self.ctrl, SimController):
                self._home = self.ctrl.arm.forward(self.ctrl.arm.home)[0]
            else:
                self._note("no home position configured")
                return
        try:
            st = self.ctrl.state()
            up = np.array([0.0, 0.0, max(st.position[2], self._home[2])])
            seqs = [self.ctrl.move_to([st.position[0], st.position[1], up[2]], None, self.p.rapid_speed),
                    self.ctrl.move_to(self._home, None, self.p.rapid_speed)]
        except ControllerError as exc:
            self._fail(f"controller: {exc}")
            return
        self._pending, self._sent = [], []
        self._sent_seqs = seqs
        self.phase = "homing"

    # ------------------------------------------------------------ faults
    def _halt(self, reason: str) -> None:
        """Stop the arm now (safe in any phase); motion needs ``resume`` afterwards."""
        try:
            self.ctrl.stop()
        except ControllerError:
            pass               # a controller that does not answer stops by its own watchdog
        self._pending = []
        self.phase = "stopped"
        self.fault = reason
        self._armed = False

    def _fail(self, reason: str) -> None:
        self._halt(reason)

    def _hold(self, reason: str) -> None:
        """Stop on a lost seam stream; a fresh seam (not ``resume``) continues the trace."""
        st = self._state
        done = [item.s for seq, item in zip(self._sent_seqs, self._sent)
                if st is not None and seq <= st.seq_done and item.s is not None]
        self._held_phase = self.phase
        self._held_s = max(done) if done else None
        self._held_after_ns = self._seam.stamp_ns if self._seam is not None else 0
        self._resume_pending = False
        self._halt(reason)
        self._armed = True
        self.phase = "held"
        self.holds += 1
        self.held_at = self.clock()

    def _resume_from_hold(self, now: float) -> None:
        self._resume_pending = False
        try:
            self.ctrl.reset()
            st = self._state = self.ctrl.state()
        except ControllerError as exc:
            self._note(f"cannot continue after the hold: {exc}")
            return
        self.fault = None
        self.phase = "idle"
        if self._held_phase == "approach" or st.fault:
            refused = self._start_trace(now)     # nothing of the seam done yet: plan it all again
            if refused:
                self._note(f"a trace on the fresh seam fails the safety check ({refused}): waiting for the next seam")
            return
        if self._held_s is not None:
            # the arm decelerated past the last move it finished: continue from where the torch is
            # along the new seam, or the first move would run backwards (a reversal the limits refuse)
            seam = self._seam
            nearest = int(np.argmin(np.linalg.norm(seam.points - np.asarray(st.position), axis=1)))
            self._held_s = min(max(self._held_s, float(seam.s[nearest])), seam.length)
        plan = self._trace_plan(self._held_s, now, st.position)
        try:
            self._check(plan, st.position)
        except SafetyError as exc:
            # the arm is at rest: keep holding for a seam whose continuation passes (as a seam
            # that fails while tracing is refused, not a reason to stop the cell)
            self._halt(f"held: continuing on the fresh seam fails the safety check ({exc})")
            self._armed = True
            self.phase = "held"
            self._held_after_ns = self._seam.stamp_ns
            self.seams_refused += 1
            return
        self._sent, self._sent_seqs = [], []
        self._pending = plan
        self._s_sent = self._held_s or 0.0
        self._anchored = True
        self.phase = "trace" if self._held_s is not None else "descend"
        self._handover(self._seam.stamp_ns, "resume")

    def _clear_fault(self) -> None:
        if self.phase == "stopped" or self.fault:
            try:
                self.ctrl.reset()
            except ControllerError as exc:
                self._note(f"reset failed: {exc}")
                return
            self.fault = None
            self.phase = "idle"

    def _note(self, text: str) -> None:
        self.last_note = text

    # ------------------------------------------------------------ status
    def progress(self) -> float:
        if self._seam is None or self._seam.length <= 0:
            return 0.0
        st = self._state
        if st is None or not self._sent_seqs:
            return 0.0 if self.traces_done == 0 else 1.0
        done = [item.s for seq, item in zip(self._sent_seqs, self._sent) if seq <= st.seq_done and item.s]
        return float(min(1.0, (max(done) if done else 0.0) / self._seam.length))

    def status(self) -> dict[str, Any]:
        st = self._state
        target = None
        if st is not None:
            nxt = next((item for seq, item in zip(self._sent_seqs, self._sent) if seq > st.seq_done), None)
            target = None if nxt is None else nxt.target.position
        return {
            "phase": self.phase, "fault": self.fault, "progress": self.progress(),
            "position": None if st is None else st.position, "tool_dir": None if st is None else st.tool_dir,
            "joints": None if st is None else st.joints, "target": target,
            "velocity": self._velocity.copy(), "seams_used": self.seams_used, "seams_refused": self.seams_refused,
            "retargets": self.retargets, "traces_done": self.traces_done,
            "seq_done": 0 if st is None else st.seq_done, "moving": False if st is None else st.moving,
            "holds": self.holds, "held_at_ns": int(self.held_at * 1e9), "seam_timeout": self.seam_timeout(),
            "controller_fault": None if st is None else st.fault,
        }
