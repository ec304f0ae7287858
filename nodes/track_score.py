"""track_score: the torch tip against the true seam, live, for cells that run on the simulator.

Graph file::

    [[nodes]]
    name = "score"
    node = "track_score"
    inputs = { truth = "camera/truth", state = "robot/state" }

Inputs: ``truth`` (reliable, from ``sim_camera``: the true centre line in the camera
frame with the camera pose ``camera_to_world``), ``state`` (reliable here, so
that no tip sample is missed: the robot node's ``weldseam/robot_state``, measured
tip ``position`` in the robot base frame, meta ``phase``) and, optionally, ``seam``
(the calibrated seams the robot gets, ``calib/seam_robot``): each one's ``path`` is
scored against the truth at its capture stamp, which tells the perception's share
of the tip error (``seam_rms_mm``) from the robot's.

Each truth frame is mapped into robot coordinates with the **true** transform,
``world_to_robot_base @ camera_to_world`` (never the learned calibration), and
kept in a :class:`weldseam.robot.track.SeamTruthTrack`. Every tip sample taken
while the robot is in its ``trace`` phase is scored against the true seam *at the
sample's instant* (linear between truth frames): distance to the seam polyline.

Figures (``io.report(tracking=...)``, so ``[graph.report] tracking = "score"``
puts them in the run summary, and on output ``score``, reliable, once a second):
``rms_mm``, ``max_mm`` (over the trace samples), ``coverage`` (share of the seam
samples the camera saw when the trace started that the tip passed within
``tolerance``), ``speed_mm_s`` (the workpiece's measured speed on the table),
``samples``, ``traces_done``, ``phase``, ``done`` (after samples were scored, a trace
finished or the robot stopped), ``seam_rms_mm`` / ``seam_max_mm`` / ``seams_scored`` (the seam paths, when
``seam`` is connected).

Parameters: ``robot_base_to_world`` (None: the simulated cell's,
:func:`weldseam.robot.sim_cell.robot_base_to_world`; or a 4 x 4 list), ``tolerance``
(0.002 m), ``record`` (None; a path: at stop, the tip samples and the truth
(subsampled to 5 Hz) are written there as ``.npz`` for ``weldseam track --plot``).
"""

from __future__ import annotations

import array
import math
from typing import Any

import numpy as np

from weldseam.graph import FatalNodeError, Message, Node, NodeIO
from weldseam.seam.metrics import polyline_distance

TRACE_PHASE = "trace"
_KEEP_TRUTH_S = 5.0          # truth kept behind the oldest tip sample still to be scored
_RECORD_TRUTH_PERIOD_NS = 200_000_000
_RECORD_MAX_FRAMES = 6000     # 20 min at 5 Hz
_RECORD_MAX_SAMPLES = 200_000


def _matrix(value: Any) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        m = None
    if m is None or m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise FatalNodeError("track_score: robot_base_to_world must be a 4 x 4 list")
    return m


def _inverse(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


class TrackScore(Node):
    """See the module docstring."""

    inputs = {"truth": "reliable", "state": "reliable", "seam": "reliable"}
    optional_inputs = {"seam"}
    outputs = {"score": "reliable"}

    def __init__(self, robot_base_to_world: Any = None, tolerance: float = 0.002, record: str | None = None):
        super().__init__()
        if robot_base_to_world is None:
            from weldseam.robot.sim_cell import robot_base_to_world as cell_base

            base = cell_base()
        else:
            base = _matrix(robot_base_to_world)
        if not (isinstance(tolerance, (int, float)) and tolerance > 0):
            raise FatalNodeError(f"track_score: tolerance {tolerance!r} must be > 0 m")
        self.world_to_robot = _inverse(base)
        self.tolerance = float(tolerance)
        self.record = record
        # truth in robot coordinates: stamps (ns), centre lines (N,3), visible (N,), robot -> workpiece (4,4)
        self._t: list[int] = []
        self._lines: list[np.ndarray] = []
        self._visible: list[np.ndarray] = []
        self._to_wp: list[np.ndarray] = []
        self._n: int | None = None
        self._pending: list[tuple[int, np.ndarray]] = []    # trace samples waiting for truth after them
        self._dist = array.array("d")     # every tip distance, m: 8 bytes a sample for hours of running
        self._covered: np.ndarray | None = None
        self._seen: np.ndarray | None = None
        self._tips_t: list[int] = []
        self._tips_p: list[np.ndarray] = []
        self._rec_t: list[int] = []
        self._rec_lines: list[np.ndarray] = []
        self._rec_wp: list[np.ndarray] = []
        self._origin: list[tuple[int, np.ndarray]] = []      # workpiece origin in the world over time
        self._phase = "?"
        self._traces_done = 0
        self._traces_at_first_sample: int | None = None
        self._warned = False
        self._seam_sq, self._seam_n, self._seam_max, self._seams_scored = 0.0, 0, 0.0, 0   # measured seams (m)
        self._seam_rec: list[tuple[int, np.ndarray]] = []

    # ------------------------------------------------------------------ inputs
    def _take(self, port: str, msg: Message, io: NodeIO) -> None:
        if port == "truth":
            self._on_truth(msg, io)
        elif port == "seam":
            self._on_seam(msg)
        else:
            was = self._phase
            self._on_state(msg)
            if self._phase == TRACE_PHASE and was != TRACE_PHASE:
                io.log("trace started: scoring the torch tip against the true seam")
            elif was == TRACE_PHASE and self._phase != TRACE_PHASE:
                self._score_pending(final=False)
                f = self.figures()
                cov = "-" if f["coverage"] is None else f"{100 * f['coverage']:.0f} %"
                io.log(f"trace ended ({self._phase}): {f['samples']} samples, rms {_mm(f['rms_mm'])}, "
                       f"max {_mm(f['max_mm'])}, coverage {cov}")
        self._score_pending(final=False)
        if not hasattr(self, "_next_report_ns") or io.now_ns() >= self._next_report_ns:
            self._next_report_ns = io.now_ns() + 1_000_000_000
            self._publish(io)

    def _on_truth(self, msg: Message, io: NodeIO) -> None:
        c2w = np.asarray(msg.meta.get("camera_to_world"), dtype=np.float64)
        line = msg.arrays.get("centerline")
        if c2w.shape != (4, 4) or line is None:
            if not self._warned:
                io.log("truth message without camera_to_world / centerline: ignored")
                self._warned = True
            return
        index = msg.arrays.get("seam_index")
        first = np.asarray(index) == 0 if index is not None else np.ones(len(line), dtype=bool)
        c2r = self.world_to_robot @ c2w
        pts = np.asarray(line, dtype=np.float64)[first] @ c2r[:3, :3].T + c2r[:3, 3]
        if self._n is None:
            self._n = len(pts)
        if len(pts) != self._n or len(pts) < 2 or (self._t and msg.stamp <= self._t[-1]):
            return
        vis = np.asarray(msg.arrays.get("visible", np.ones(len(line), dtype=bool)), dtype=bool)[first]
        w2wp = msg.meta.get("workpiece_to_world")
        to_wp = np.eye(4)
        if w2wp is not None:
            wp = np.asarray(w2wp, dtype=np.float64)
            to_wp = _inverse(wp) @ _inverse(self.world_to_robot)       # robot -> workpiece
            self._origin.append((int(msg.stamp), wp[:3, 3].copy()))
            if len(self._origin) > 2000:
                del self._origin[:1000]
        self._t.append(int(msg.stamp))
        self._lines.append(pts)
        self._visible.append(vis)
        self._to_wp.append(to_wp)
        if self.record and self._tracing() and len(self._rec_t) < _RECORD_MAX_FRAMES and \
                (not self._rec_t or msg.stamp - self._rec_t[-1] >= _RECORD_TRUTH_PERIOD_NS):
            self._rec_t.append(int(msg.stamp))
            self._rec_lines.append(pts)
            self._rec_wp.append(to_wp)
        # keep what the pending samples (and the next ones) can still need
        oldest = self._pending[0][0] if self._pending else self._t[-1]
        keep_from = np.searchsorted(self._t, oldest - int(_KEEP_TRUTH_S * 1e9))
        if keep_from > 1:
            k = int(keep_from) - 1
            del self._t[:k], self._lines[:k], self._visible[:k], self._to_wp[:k]

    def _tracing(self) -> bool:
        return self._phase in ("approach", "descend", TRACE_PHASE)

    def _on_state(self, msg: Message) -> None:
        self._phase = str(msg.meta.get("phase", "?"))
        self._traces_done = int(msg.meta.get("traces_done", self._traces_done) or 0)
        if self._phase != TRACE_PHASE:
            return
        p = msg.arrays.get("position")
        if p is None or msg.stamp <= 0:
            return
        p = np.asarray(p, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            return
        if self._traces_at_first_sample is None:
            self._traces_at_first_sample = self._traces_done
        self._pending.append((int(msg.stamp), p))

    def _on_seam(self, msg: Message) -> None:
        path = msg.arrays.get("path")
        if path is None or msg.meta.get("status", "ok") != "ok" or msg.frame_id != "robot_base" or not self._t:
            return
        path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
        if len(path) == 0 or not (self._t[0] <= msg.stamp <= self._t[-1]):
            return
        line, _ = self._line_at(int(msg.stamp))
        d = polyline_distance(path, line)   # all points at once (a loop per point cost ~15 % of a core)
        self._seam_sq += float(np.sum(d ** 2))
        self._seam_n += len(d)
        self._seam_max = max(self._seam_max, float(d.max()))
        self._seams_scored += 1
        if self.record and len(self._seam_rec) < 5000:
            self._seam_rec.append((int(msg.stamp), path))

    # ------------------------------------------------------------------ scoring
    def _line_at(self, stamp: int) -> tuple[np.ndarray, np.ndarray]:
        t = self._t
        if stamp <= t[0]:
            return self._lines[0], self._visible[0]
        if stamp >= t[-1]:
            return self._lines[-1], self._visible[-1]
        j = int(np.searchsorted(t, stamp))
        f = (stamp - t[j - 1]) / (t[j] - t[j - 1])
        return (1 - f) * self._lines[j - 1] + f * self._lines[j], self._visible[j - 1] | self._visible[j]

    def _score_pending(self, final: bool) -> None:
        if not self._t:
            return
        done = 0
        for stamp, p in self._pending:
            if stamp > self._t[-1] and not final:
                break          # the truth after this sample has not arrived yet
            line, vis = self._line_at(stamp)
            if self._covered is None:
                self._covered = np.zeros(len(line), dtype=bool)
                self._seen = vis.copy()    # what the camera saw when the trace started
            self._dist.append(float(polyline_distance(p[None], line)[0]))
            self._covered |= np.linalg.norm(line - p, axis=1) <= self.tolerance
            if self.record and len(self._tips_t) < _RECORD_MAX_SAMPLES:    # only a recording needs them
                self._tips_t.append(stamp)
                self._tips_p.append(p)
            done += 1
        del self._pending[:done]

    def figures(self) -> dict[str, Any]:
        d = np.asarray(self._dist)
        cov = None
        if self._covered is not None and self._seen is not None and self._seen.any():
            cov = float(self._covered[self._seen].mean())
        return {
            "rms_mm": float(np.sqrt(np.mean(d ** 2)) * 1000) if len(d) else None,
            "max_mm": float(d.max() * 1000) if len(d) else None,
            "speed_mm_s": self._speed_mm_s(),
            "coverage": cov,
            "samples": int(len(d)),
            "traces_done": self._traces_done,
            "phase": self._phase,
            # the trace is over: finished, or the robot stopped (a fault: only an operator resumes it)
            "done": bool(len(d) and self._traces_at_first_sample is not None
                         and (self._traces_done > self._traces_at_first_sample or self._phase == "stopped")),
            **self._seam_figures(),
        }

    def _seam_figures(self) -> dict[str, Any]:
        if not self._seam_n:
            return {"seam_rms_mm": None, "seam_max_mm": None, "seams_scored": 0}
        return {"seam_rms_mm": math.sqrt(self._seam_sq / self._seam_n) * 1000, "seam_max_mm": self._seam_max * 1000,
                "seams_scored": self._seams_scored}

    def _speed_mm_s(self) -> float | None:
        if len(self._origin) < 2:
            return None
        t = np.array([o[0] for o in self._origin], dtype=np.float64) * 1e-9
        x = np.array([o[1] for o in self._origin])
        if t[-1] - t[0] <= 0:
            return None
        path = float(np.sum(np.linalg.norm(np.diff(x[:, :2], axis=0), axis=1)))
        return path / (t[-1] - t[0]) * 1000.0

    def _publish(self, io: NodeIO) -> None:
        fig = self.figures()
        io.report(tracking=fig)
        io.send("score", Message("weldseam/track_score", stamp=io.now_ns(), frame_id="robot_base",
                                 meta={k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                       for k, v in fig.items()}))

    # ------------------------------------------------------------------ lifecycle
    def run(self, io: NodeIO) -> None:
        # Its own loop, not on_input: a quiet second publishes the figures so far.
        self._io = io
        while not io.stopping:
            got = io.recv(timeout=1.0)
            if got is not None:
                self._take(*got, io)
            elif io.now_ns() >= getattr(self, "_next_report_ns", 0):
                self._next_report_ns = io.now_ns() + 1_000_000_000
                self._publish(io)

    def stop(self) -> None:
        self._score_pending(final=True)
        io = getattr(self, "_io", None)
        if io is not None:
            io.report(tracking=self.figures())
        if self.record:
            self.write_record(self.record)

    def write_record(self, path: str) -> None:
        """The scored tip samples and the truth (robot frame) as ``.npz`` (see :func:`load_record`)."""
        from weldseam.fileio import atomic_path

        n = self._n or 0
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, tip_stamps=np.asarray(self._tips_t, dtype=np.int64),
                         tips=np.asarray(self._tips_p, dtype=np.float64).reshape(-1, 3),
                         truth_stamps=np.asarray(self._rec_t, dtype=np.int64),
                         truth_lines=np.asarray(self._rec_lines, dtype=np.float64).reshape(-1, n, 3),
                         truth_to_workpiece=np.asarray(self._rec_wp, dtype=np.float64).reshape(-1, 4, 4),
                         tip_dist=np.asarray(self._dist[:len(self._tips_t)], dtype=np.float64),
                         seen=np.zeros(n, dtype=bool) if self._seen is None else self._seen,
                         seam_stamps=np.asarray([s[0] for s in self._seam_rec], dtype=np.int64),
                         seam_paths=np.asarray(np.concatenate([s[1] for s in self._seam_rec])
                                               if self._seam_rec else np.zeros((0, 3))),
                         seam_sizes=np.asarray([len(s[1]) for s in self._seam_rec], dtype=np.int64))


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} mm"


def load_record(path: str):
    """``(tip_stamps (M,), tips (M,3), SeamTruthTrack)`` from a :meth:`TrackScore.write_record` file."""
    from weldseam.robot.track import SeamTruthTrack

    with np.load(path) as z:
        truth = SeamTruthTrack()
        for t, line, wp in zip(z["truth_stamps"], z["truth_lines"], z["truth_to_workpiece"]):
            truth.add(int(t), line, wp)
        return z["tip_stamps"].copy(), z["tips"].copy(), truth
