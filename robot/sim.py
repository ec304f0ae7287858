"""A simulated controller of a 5-DOF welding arm.

:class:`SimArm` is the controller's core, a plain object stepped one servo
period at a time: it validates each move like a real controller (inverse
kinematics of the target and of points along the straight line to it, joint
limits, branch continuity), interpolates with :class:`CartesianPlanner` at
``rate_hz``, solves the IK every period seeded with the current joints, checks
joint speed limits (a fault stops the arm, as a following/speed error does on a
real controller) and adds repeatability noise: an Ornstein-Uhlenbeck drift per
joint with a 0.2 s time constant, scaled so that the tip's spread is about
``repeatability_m / 3`` (ISO 9283 quotes repeatability as mean + 3 sigma).

:class:`SimController` puts it behind the :class:`Controller` interface, on a
real-time thread (``clock="realtime"``) or on a virtual clock
(``clock="virtual"``: nothing moves until someone waits, and waiting advances
the simulation as fast as the CPU goes, deterministically).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from weldseam.robot.controller import (
    Controller,
    ControllerDisconnected,
    ControllerFault,
    ControllerState,
    ReachabilityError,
)
from weldseam.robot.kinematics import Arm, IKFailure
from weldseam.robot.motion import CartesianPlanner, PlannerLimits
from weldseam.robot.workspace import DEFAULT_WORKSPACE, Workspace

__all__ = ["SimArm", "SimController"]

_LINE_CHECK_STEP = 0.005   # m between IK checks along a move
_BRANCH_JUMP = 0.35        # rad: a joint change this large between checks means a branch flip


class SimArm:
    """The simulated controller core (not thread safe; :class:`SimController` locks it).

    workspace: the controller's own box and tip speed limit, checked on every move
    (a :class:`Workspace`, or None for the arm's whole reach, as kinematics tests need).
    """

    def __init__(self, arm: Arm | None = None, rate_hz: float = 250.0, buffer_depth: int = 16,
                 limits: PlannerLimits = PlannerLimits(), repeatability_m: float = 0.0, seed: int = 0,
                 joints=None, workspace: Workspace | None = DEFAULT_WORKSPACE):
        self.arm = arm or Arm()
        self.workspace = workspace
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.buffer_depth = int(buffer_depth)
        self.repeatability_m = float(repeatability_m)
        self._rng = np.random.default_rng(seed)
        q0 = self.arm.home if joints is None else np.asarray(joints, dtype=np.float64)
        if not self.arm.within_limits(q0):
            raise ValueError("start joints outside the joint limits")
        self.q_cmd = q0.copy()
        self._noise = np.zeros(5)
        p, d = self.arm.forward(q0)
        self.planner = CartesianPlanner(p, d, limits)
        self._q_end = q0.copy()            # joints at the end of the buffer (seed for validation)
        self.seq_accepted = 0
        self.fault: str | None = None
        self.fault_code = 0
        self.t = 0.0                       # simulated time, s
        self.max_joint_speed_seen = np.zeros(5)

    # -- commands ----------------------------------------------------------
    def submit(self, seq: int, position, tool_dir, speed: float, blend: bool) -> None:
        """Validate and buffer one move (raises ReachabilityError, ControllerFault, ValueError)."""
        if self.fault:
            raise ControllerFault(self.fault, self.fault_code)
        if self.planner.buffered >= self.buffer_depth:
            raise BufferError("motion buffer full")
        if seq <= self.seq_accepted:
            raise ValueError(f"move seq {seq} not after the last accepted one ({self.seq_accepted})")
        p1 = np.asarray(position, dtype=np.float64).reshape(3)
        if self.workspace is not None:
            why = self.workspace.outside(p1)
            if why:
                raise ReachabilityError(f"{why} (controller limit)")
            why = self.workspace.too_fast(speed)
            if why:
                raise ValueError(f"{why} (controller limit)")
        p0, d0 = self.planner.end_pose()
        d1 = d0 if tool_dir is None else np.asarray(tool_dir, dtype=np.float64) / np.linalg.norm(tool_dir)
        q_end = self._validate_line(p0, d0, p1, d1)
        self.planner.append(seq, p1, d1, speed, blend)
        self._q_end = q_end
        self.seq_accepted = seq

    def _validate_line(self, p0, d0, p1, d1) -> np.ndarray:
        length = float(np.linalg.norm(p1 - p0))
        angle = math.acos(max(-1.0, min(1.0, float(d0 @ d1))))
        n = max(1, int(math.ceil(max(length / _LINE_CHECK_STEP, angle / 0.1))))
        q = self._q_end
        for i in range(1, n + 1):
            f = i / n
            p = p0 + f * (p1 - p0)
            d = d0 + f * (d1 - d0) if angle < 1e-9 else _slerp(d0, d1, angle, f)
            try:
                q_next = self.arm.inverse(p, d, seed=q)
            except IKFailure as exc:
                where = "target" if i == n else f"point {f * length * 1000:.0f} mm along the move"
                raise ReachabilityError(f"{where} {np.round(p, 4).tolist()} unreachable: {exc}") from None
            if np.max(np.abs(q_next - q)) > _BRANCH_JUMP + angle:
                raise ReachabilityError(
                    f"move to {np.round(p1, 4).tolist()} passes a singularity (joint branch change)")
            q = q_next
        return q

    def stop(self, message: str = "stop requested", code: int = 1) -> None:
        """Decelerate to rest at the planner's stop deceleration and refuse moves until reset."""
        self.planner.stop()
        if self.fault is None:
            self.fault, self.fault_code = message, code

    def reset(self) -> None:
        """Clear a fault; the buffer is empty afterwards, the arm where it stopped."""
        if self.planner.moving:
            self.planner.stop()
            while self.planner.moving:
                self._tick()
        self.planner.clear()
        self.fault, self.fault_code = None, 0
        self._q_end = self.q_cmd.copy()
        # after a fault the commanded pose restarts at the measured one
        p, d = self.arm.forward(self.q_cmd)
        self.planner = CartesianPlanner(p, d, self.planner.limits)
        self.planner.seq_done = self.seq_accepted

    # -- servo loop --------------------------------------------------------
    def step(self) -> None:
        """One servo period."""
        self._tick()

    def _tick(self) -> None:
        self.t += self.dt
        if self.planner.moving:
            p, d = self.planner.step(self.dt)
            try:
                q = self.arm.inverse(p, d, seed=self.q_cmd)
            except IKFailure as exc:
                self._fault(f"path left the workspace at {np.round(p, 4).tolist()}: {exc}", 2)
                return
            rate = np.abs(q - self.q_cmd) / self.dt
            over = rate > self.arm.max_speed * 1.001
            if over.any():
                j = int(np.argmax(over))
                self._fault(f"joint {j + 1} speed limit ({math.degrees(rate[j]):.0f} deg/s > "
                            f"{math.degrees(self.arm.max_speed[j]):.0f} deg/s)", 3)
                return
            self.max_joint_speed_seen = np.maximum(self.max_joint_speed_seen, rate)
            self.q_cmd = q
        if self.repeatability_m > 0:
            alpha = math.exp(-self.dt / 0.2)
            sigma = self.repeatability_m / 3.0 / 0.6
            self._noise = alpha * self._noise + sigma * math.sqrt(1 - alpha * alpha) * self._rng.standard_normal(5)

    def _fault(self, message: str, code: int) -> None:
        # the drives stop where they are: commanded joints hold, the buffer is lost
        self.fault, self.fault_code = message, code
        self.planner.clear()

    # -- feedback ----------------------------------------------------------
    @property
    def joints(self) -> np.ndarray:
        return self.q_cmd + self._noise

    def snapshot(self, stamp: int) -> ControllerState:
        q = self.joints
        p, d = self.arm.forward(q)
        return ControllerState(position=p, tool_dir=d, joints=q, moving=self.planner.moving,
                               fault=self.fault, seq_done=self.planner.seq_done,
                               seq_accepted=self.seq_accepted, buffered=self.planner.buffered,
                               stamp=stamp, extra={"speed": self.planner.speed, "t": self.t})


def _slerp(d0, d1, angle, f):
    s = math.sin(angle)
    out = (math.sin((1 - f) * angle) / s) * d0 + (math.sin(f * angle) / s) * d1
    return out / np.linalg.norm(out)


class SimController(Controller):
    """The simulated arm behind the :class:`Controller` interface.

    clock: "realtime" (a servo thread at ``rate_hz``) or "virtual" (time moves only
    while someone waits: ``wait_*``, a blocking ``move_to``, ``advance``).
    Other options go to :class:`SimArm` (``rate_hz``, ``buffer_depth``, ``limits``,
    ``repeatability_m``, ``seed``, ``joints``, ``arm``).
    """

    def __init__(self, clock: str = "realtime", **options):
        if clock not in ("realtime", "virtual"):
            raise ValueError(f"clock must be realtime or virtual, not {clock!r}")
        self.clock = clock
        self._options = options
        self.sim = SimArm(**options)
        self.rate_hz = self.sim.rate_hz
        self.buffer_depth = self.sim.buffer_depth
        self.n_joints = 5
        self.deadline_s = 0.5
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = False
        self._connected = False
        self._epoch_ns = time.time_ns()
        self.overruns = 0
        self.trace: list[tuple[float, np.ndarray]] | None = None   # (t, tip) per period when recording

    @property
    def arm(self) -> Arm:
        return self.sim.arm

    # -- lifecycle ---------------------------------------------------------
    def connect(self) -> None:
        with self._lock:
            if self._connected:
                return
            self._connected = True
            if self.clock == "realtime":
                self._running = True
                self._thread = threading.Thread(target=self._servo_loop, name="sim-controller", daemon=True)
                self._thread.start()

    def close(self) -> None:
        with self._lock:
            if not self._connected:
                return
            self.sim.stop()
            self._connected = False
            self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _servo_loop(self) -> None:
        dt = self.sim.dt
        next_t = time.monotonic()
        while self._running:
            with self._lock:
                self._tick_locked()
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:            # far behind (machine busy): do not sprint to catch up
                self.overruns += 1
                next_t = time.monotonic()

    def _tick_locked(self) -> None:
        self.sim.step()
        if self.trace is not None:
            self.trace.append((self._stamp() * 1e-9, self.sim.arm.forward(self.sim.joints)[0]))

    def _stamp(self) -> int:
        if self.clock == "virtual":
            return self._epoch_ns + int(round(self.sim.t * 1e9))
        return time.time_ns()

    def _check(self) -> None:
        if not self._connected:
            raise ControllerDisconnected("simulated controller not connected")

    # -- virtual clock -----------------------------------------------------
    def advance(self, seconds: float) -> None:
        """Run the simulation for ``seconds`` of simulated time (virtual clock only)."""
        if self.clock != "virtual":
            raise RuntimeError("advance() is for the virtual clock; the real-time one runs by itself")
        with self._lock:
            for _ in range(max(1, int(round(seconds * self.rate_hz)))):
                self._tick_locked()

    def _now(self) -> float:
        return self.sim.t if self.clock == "virtual" else time.monotonic()

    def _pause(self) -> None:
        if self.clock == "virtual":
            with self._lock:
                self._tick_locked()
        else:
            time.sleep(1.0 / self.rate_hz)

    # -- Controller --------------------------------------------------------
    def move_to(self, position, tool_dir=None, speed: float = 0.01, *, blend: bool = False,
                timeout: float | None = None) -> int:
        self._check()
        deadline = None if timeout is None else self._now() + timeout
        while True:
            with self._lock:
                if self.sim.fault:
                    raise ControllerFault(self.sim.fault, self.sim.fault_code)
                if self.sim.planner.buffered < self.sim.buffer_depth:
                    seq = self.sim.seq_accepted + 1
                    self.sim.submit(seq, position, tool_dir, speed, blend)
                    return seq
            if deadline is not None and self._now() >= deadline:
                raise TimeoutError("controller motion buffer full")
            self._pause()

    def stop(self) -> None:
        with self._lock:
            self.sim.stop()

    def reset(self) -> None:
        with self._lock:
            self.sim.reset()

    def state(self) -> ControllerState:
        self._check()
        with self._lock:
            return self.sim.snapshot(self._stamp())

    def free_slots(self) -> int:
        with self._lock:
            return max(0, self.sim.buffer_depth - self.sim.planner.buffered)
