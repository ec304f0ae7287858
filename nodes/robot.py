"""Robot node: seam paths in robot coordinates in, controller moves out.

Inputs
    ``seam_robot`` (reliable): ``path`` (K,3) m in the robot base frame, start to end,
    optional ``torch_dir`` (K,3); ``frame_id`` must be ``robot_base`` (the calibration
    transform's output) and ``meta.status`` "ok" ("no_seam" results are skipped).
    ``command`` (reliable): ``meta.command`` = stop | resume | home | start.
Outputs
    ``state`` (latest, ``weldseam/robot_state``): measured ``position`` (3,), ``tool_dir`` (3,),
    ``joints`` (5,), the active ``target`` (3,) (NaN when none), the estimated workpiece
    ``velocity`` (3,); meta ``phase``, ``fault``, ``progress`` (0..1), ``seq_done``,
    ``moving``, ``retargets``, ``traces_done``. Stamped with the controller's measurement time.
    ``command_out`` (reliable, ``weldseam/robot_command``): one message per plan handed to
    the controller (a new trace or a re-target), stamped with the *capture* stamp of the seam
    it was planned on, ``meta.handover_ns`` when it was handed over (so frame -> robot command
    latency is ``handover_ns - stamp``), ``targets`` (N,3): the next moves of the plan.

Parameters: ``controller`` (spec for :func:`weldseam.robot.open_controller`, default "sim"),
``controller_options`` (table), ``tick_hz`` (control loop, default 125), ``state_hz``
(default 50), ``torch`` ("seam": the torch axis follows the seam's ``torch_dir``, which
points out of the material (the seam pipeline's and the simulator's convention), so the
torch axis, pointing into the work, is its negative; "fixed": always ``tool_dir``, for a
wrist that cannot follow the joint's normal); ``min_confidence`` (0..1, default 0.4, the
seam pipeline's own default): a seam whose ``meta.confidence`` (the seam pipeline's,
an addition to CONTRACTS section 1) is below it is never welded: it neither starts a trace
nor re-targets one, and the state's meta says so (``low_confidence`` count, ``refusal`` the
last reason); a seam without a confidence (a producer that does not rate its seams) is
taken as it is; everything else is a
:class:`weldseam.robot.tracker.TrackerParams` field (SI units), e.g. ``speed = 0.01``, ``mode = "track"``, ``workspace_lo = [...]``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO


class RobotNode(Node):
    inputs = {"seam_robot": "reliable", "command": "reliable"}
    outputs = {"state": "latest", "command_out": "reliable"}

    @classmethod
    def check_params(cls, params):
        node = cls(**params)            # validates torch, rates and every tracker parameter
        from weldseam.errors import InputError
        from weldseam.robot import open_controller

        try:
            open_controller(node.spec, **node.controller_options)     # built, not connected
        except (InputError, TypeError, ValueError) as exc:
            raise FatalNodeError(f"robot: controller {node.spec!r}: {exc}") from None

    def __init__(self, controller: str = "sim", controller_options: dict | None = None, tick_hz: float = 125.0,
                 state_hz: float = 50.0, torch: str = "seam", min_confidence: float = 0.4, **params: Any):
        super().__init__(controller=controller, min_confidence=min_confidence, **params)
        if not (isinstance(min_confidence, (int, float)) and 0.0 <= float(min_confidence) <= 1.0):
            raise FatalNodeError(f"robot: min_confidence must be in [0, 1], not {min_confidence!r}")
        self.min_confidence = float(min_confidence)
        self.low_confidence = 0
        self.refusal = ""
        if torch not in ("seam", "fixed"):
            raise FatalNodeError(f"robot: torch must be \"seam\" or \"fixed\", not {torch!r}")
        self.follow_seam_torch = torch == "seam"
        from weldseam.robot.tracker import TrackerParams

        try:
            self.tracker_params = TrackerParams.from_dict(params)
        except (TypeError, ValueError) as exc:
            raise FatalNodeError(f"robot: {exc}") from None
        if not all(isinstance(v, (int, float)) and 1 <= v <= 1000 for v in (tick_hz, state_hz)):
            raise FatalNodeError(f"robot: tick_hz and state_hz must be 1..1000 Hz, got {tick_hz!r}, {state_hz!r}")
        self.spec = controller
        self.controller_options = dict(controller_options or {})
        self.tick_s = 1.0 / float(tick_hz)
        self.state_s = 1.0 / float(state_hz)
        self.controller = None
        self.tracker = None

    def start(self, io: NodeIO) -> None:
        from weldseam.errors import InputError
        from weldseam.robot import open_controller
        from weldseam.robot.tracker import SeamTracker

        try:
            self.controller = open_controller(self.spec, **self.controller_options)
        except (InputError, TypeError, ValueError) as exc:
            raise FatalNodeError(f"robot: controller {self.spec!r}: {exc}") from None
        self.controller.connect()        # ControllerDisconnected: the supervisor restarts us with backoff
        self.tracker = SeamTracker(self.controller, self.tracker_params, clock=lambda: io.now_ns() * 1e-9)
        io.log(f"controller {self.spec} connected; mode {self.tracker_params.mode}, "
               f"{self.tracker_params.speed * 1000:g} mm/s")

    def run(self, io: NodeIO) -> None:
        next_state = 0.0
        phase = None
        while not io.stopping:
            got = io.recv(timeout=self.tick_s)
            if got is not None:
                self._handle(*got, io)
            down = io.upstream_down()
            if down:
                # the supervisor saw a node feeding us die or hang: stop now, not at seam_timeout
                name, why = next(iter(down.items()))
                self.tracker.on_source_lost(f"node {name!r} reported down: {why}")
            self.tracker.tick()
            if self.tracker.phase != phase:
                why = f": {self.tracker.fault}" if self.tracker.phase in ("held", "stopped") else ""
                io.log(f"phase {phase or 'start'} -> {self.tracker.phase}{why}")
                phase = self.tracker.phase
            self._publish_commands(io)
            now = time.monotonic()
            if now >= next_state:
                next_state = now + self.state_s
                self._publish_state(io)

    def _handle(self, port: str, msg: Message, io: NodeIO) -> None:
        if port == "command":
            cmd = msg.meta.get("command", msg.meta.get("cmd", ""))
            io.log(f"command {cmd!r}")
            self.tracker.on_command(cmd)
            return
        path = msg.arrays.get("path")
        if path is None or msg.meta.get("status", "ok") == "no_seam":
            return
        confidence = msg.meta.get("confidence")
        if confidence is not None and not float(confidence) >= self.min_confidence:
            self.low_confidence += 1
            self.refusal = (f"seam {msg.seq}: confidence {float(confidence):.2f} is below "
                            f"min_confidence {self.min_confidence:.2f}; not welding it")
            if self.low_confidence in (1, 10, 100, 1000):
                io.log(f"{self.refusal} [{self.low_confidence} so far]")
            return
        torch_dir = msg.arrays.get("torch_dir") if self.follow_seam_torch else None
        if torch_dir is not None:
            torch_dir = -np.asarray(torch_dir, dtype=np.float64)   # out of the material -> torch axis into it
        used = self.tracker.on_seam(np.array(path, dtype=np.float64), torch_dir,
                                    stamp_ns=msg.stamp, frame_id=msg.frame_id, meta=msg.meta)
        if not used and self.tracker.seams_refused in (1, 10, 100, 1000):
            io.log(f"seam refused: {self.tracker.last_note} [{self.tracker.seams_refused} so far]")

    def _publish_commands(self, io: NodeIO) -> None:
        for c in self.tracker.drain_commands():
            io.send("command_out", Message(
                "weldseam/robot_command", stamp=c["stamp_ns"], frame_id="robot_base",
                arrays={"targets": np.asarray(c["targets"], dtype=np.float64).reshape(-1, 3)},
                meta={"handover_ns": c["handover_ns"], "kind": c["kind"], "phase": c["phase"],
                      "latency_ms": (c["handover_ns"] - c["stamp_ns"]) / 1e6}))

    def _publish_state(self, io: NodeIO) -> None:
        s = self.tracker.status()
        st = self.tracker._state
        nan3 = np.full(3, np.nan)
        arrays = {
            "position": nan3 if s["position"] is None else np.asarray(s["position"], dtype=np.float64),
            "tool_dir": nan3 if s["tool_dir"] is None else np.asarray(s["tool_dir"], dtype=np.float64),
            "joints": np.full(5, np.nan) if s["joints"] is None else np.asarray(s["joints"], dtype=np.float64),
            "target": nan3 if s["target"] is None else np.asarray(s["target"], dtype=np.float64),
            "velocity": np.asarray(s["velocity"], dtype=np.float64),
        }
        meta = {k: s[k] for k in ("phase", "fault", "progress", "seq_done", "moving", "retargets", "traces_done",
                                  "seams_used", "seams_refused", "controller_fault", "holds", "held_at_ns",
                                  "seam_timeout")}
        meta["progress"] = float(meta["progress"])
        meta["low_confidence"] = self.low_confidence
        meta["refusal"] = self.refusal
        io.send("state", Message("weldseam/robot_state", stamp=st.stamp if st is not None else 0,
                                 frame_id="robot_base", arrays=arrays, meta=meta))
        io.report(robot={"phase": s["phase"], "fault": s["fault"], "retargets": s["retargets"], "holds": s["holds"],
                         "traces_done": s["traces_done"]})

    def stop(self) -> None:
        if self.controller is not None:
            try:
                self.controller.stop()
            except Exception:   # closing: the controller's own watchdog covers a dead link
                pass
            self.controller.close()
