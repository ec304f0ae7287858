"""``weldseam track --sim``: the whole cell on the simulator, the torch tip scored against the true seam.

CONTRACTS.md section 8. The command writes a graph file for the simulated cell
(:func:`track_graph_toml`: ``sim_camera`` -> ``seam`` -> ``calib_transform`` ->
``robot`` on the simulated controller, and ``track_score`` on the camera's truth and
the robot's state), runs it with the graph runtime (one process per node over
Zenoh, or ``--inproc``), stops when the robot has finished its trace (or after
``--duration``, or when a moving workpiece turns round at the end of its run), and
prints / writes the figures. Nothing heavy is imported at module import time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

#: the longest run without --duration, s
MAX_DURATION_S = 180.0
#: the workpiece's run through the cell (sim_camera span_m), m: it starts at one end
RUN_LENGTH_M = 0.6
CONTRACT_KEYS = ("speed_mm_s", "rms_mm", "max_mm", "coverage", "latency_ms_p50", "latency_ms_p99", "frames",
                 "dropped")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track", help="run the whole cell on the simulator and score the torch against the true seam",
        description="Run the cell over Zenoh with the simulator as the camera (a workpiece sliding at --speed "
                    "mm/s; 0 = static), the seam pipeline, the bundled calibration, the robot node and the "
                    "simulated controller; score the torch tip against the true seam (mapped into robot "
                    "coordinates with the true camera pose, not the calibration). Stops when the robot has "
                    "traced the seam once (or after --duration).")
    p.add_argument("--sim", action="store_true", help="the simulated camera and controller (the only mode so far)")
    p.add_argument("--family", default="paper_curved", help="workpiece family (weldseam sim list; default paper_curved)")
    p.add_argument("--speed", type=float, default=0.0, metavar="MM_PER_S",
                   help="workpiece speed on the table, mm/s (default 0: static)")
    p.add_argument("--duration", type=float, metavar="S",
                   help=f"stop after S seconds at the latest (default: when the trace is done, at most "
                        f"{MAX_DURATION_S:g} s)")
    p.add_argument("--seed", type=int, default=0, help="scene seed (workpiece, layout, noise; default 0)")
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.add_argument("--plot", metavar="PNG", help="top view of the traced path against the true seam")
    p.add_argument("--record", metavar="NPZ", help="also keep the scored tip samples and the true seam (robot "
                                                  "frame) as .npz (weldseam.nodes.track_score.load_record)")
    p.add_argument("--inproc", action="store_true", help="all nodes as threads of this process (one Zenoh session)")
    p.add_argument("--fps", type=float, default=10.0, help="camera frame rate, Hz (default 10)")
    p.add_argument("--weld-speed", type=float, default=10.0, metavar="MM_PER_S",
                   help="torch speed along the seam relative to the workpiece, mm/s (default 10)")
    p.add_argument("--direction", type=float, default=90.0, metavar="DEG",
                   help="direction the workpiece moves in, degrees from world +x (default 90: across the "
                        "robot's front)")
    p.add_argument("--device", default="cpu", help="Warp device of the simulator and the seam pipeline (default cpu)")
    p.add_argument("--calibration", metavar="MODEL.json",
                   help="calibration model (default: the bundled graph/cells/sim_calibration.json, collected for "
                        "this camera mount)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run_track)


def bundled_calibration() -> Path:
    import weldseam.graph

    return Path(weldseam.graph.__file__).resolve().parent / "cells" / "sim_calibration.json"


def _toml(value: Any) -> str:
    """A TOML value (strings, numbers, booleans, lists of them) from Python."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"not a finite number: {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)            # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(f"no TOML for {type(value).__name__}")


def _table(params: dict[str, Any]) -> str:
    return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in params.items() if v is not None) + " }"


def track_graph_toml(*, prefix: str, family: str, seed: int, speed_mm_s: float, fps: float, weld_speed_m_s: float,
                     direction_deg: float, device: str, calibration: str, record: str | None = None) -> str:
    """The simulated tracking cell as a graph file (what ``weldseam run`` takes)."""
    camera = {"family": family, "seed": seed, "fps": fps, "speed_mm_s": speed_mm_s, "direction_deg": direction_deg,
              "span_m": RUN_LENGTH_M, "camera_to_world": "cell", "device": device}
    robot = {"controller": "sim", "mode": "track", "speed": weld_speed_m_s, "torch": "fixed",
             # well above the seam pipeline's period (1-3 s on a loaded 2-core CPU), else the arm stops between seams
             "seam_timeout": 5.0}
    return f"""# weldseam track --sim: the simulated cell (generated; see weldseam/apps/track.py)
[graph]
name = "track"
prefix = {_toml(prefix)}
stats_period_s = 2.0

[graph.report]
end_to_end = "robot/command_out"
seams = "seam/seam"
commands = "robot/command_out"
tracking = "score"

[zenoh]
mode = "peer"
shm = true

[[nodes]]
name = "camera"
node = "sim_camera"
params = {_table(camera)}

[[nodes]]
name = "seam"
node = "seam"
params = {_table({"device": device})}
inputs.frame = "camera/frame"

[[nodes]]
name = "calib"
node = "calib_transform"
params = {_table({"model": calibration})}
inputs.seam = "seam/seam"

[[nodes]]
name = "robot"
node = "robot"
params = {_table(robot)}
inputs.seam_robot = "calib/seam_robot"
inputs.command = {{ key = {_toml(prefix + "/robot/command")}, external = true }}

[[nodes]]
name = "score"
node = "track_score"
params = {_table({"record": record})}
inputs.truth = "camera/truth"
inputs.state = "robot/state"
inputs.seam = "calib/seam_robot"
"""


def _check_args(args: argparse.Namespace) -> None:
    from weldseam.errors import InputError, UsageError

    if not args.sim:
        raise UsageError("track: only --sim is available (a real camera and robot run as a cell: weldseam run CELL.toml)")
    if not (0.0 <= args.speed <= 200.0):
        raise UsageError(f"track: --speed {args.speed:g} mm/s is outside 0-200")
    if args.duration is not None and not (0 < args.duration <= 3600):
        raise UsageError("track: --duration must be a positive number of seconds (at most 3600)")
    if not (0 < args.fps <= 60):
        raise UsageError(f"track: --fps {args.fps:g} is outside 0-60")
    if not (0 < args.weld_speed <= 100):
        raise UsageError(f"track: --weld-speed {args.weld_speed:g} mm/s is outside 0-100")
    from weldseam.sim import FAMILIES

    if args.family not in FAMILIES:
        raise UsageError(f"track: unknown family {args.family!r} (valid: {', '.join(FAMILIES)})")
    for out in (args.json, args.plot, args.record):
        if out and not Path(out).resolve().parent.is_dir():
            raise InputError("output folder does not exist", Path(out).resolve().parent)
    if args.calibration and not Path(args.calibration).is_file():
        raise InputError("calibration model not found", args.calibration)


def run_track(args: argparse.Namespace) -> int:
    import signal
    import tempfile

    _check_args(args)
    from weldseam.graph import GraphFatalError, Supervisor, load_graph

    calibration = str(Path(args.calibration).resolve()) if args.calibration else str(bundled_calibration())
    duration = args.duration if args.duration is not None else MAX_DURATION_S
    if args.speed > 0:   # one pass: the workpiece turns round at the end of its run, and so would the score
        duration = min(duration, RUN_LENGTH_M / (args.speed / 1000.0))
    with tempfile.TemporaryDirectory(prefix="weldseam-track-") as tmp:
        record = os.path.join(tmp, "track.npz")
        graph_path = os.path.join(tmp, "track.toml")
        prefix = f"weldseam/track_{os.getpid()}_{time.monotonic_ns() % 1_000_000}"
        Path(graph_path).write_text(track_graph_toml(
            prefix=prefix, family=args.family, seed=args.seed, speed_mm_s=float(args.speed), fps=float(args.fps),
            weld_speed_m_s=args.weld_speed / 1000.0, direction_deg=float(args.direction), device=args.device,
            calibration=calibration, record=record), encoding="utf-8")
        graph = load_graph(graph_path)
        sup = Supervisor(graph, inproc=args.inproc, duration_s=duration, quiet=True)
        watcher = _Watcher(sup, progress=not args.quiet and sys.stderr.isatty())
        previous = {s: signal.signal(s, sup.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        watcher.start()
        try:
            summary = sup.run()
        finally:
            watcher.stop()
            for s, h in previous.items():
                signal.signal(s, h)
        if sup.fatal:
            raise GraphFatalError(sup.fatal)
        figures = track_figures(summary, args, calibration)
        print(format_table(figures))
        if args.json:
            from weldseam.fileio import write_json_atomic

            write_json_atomic(args.json, figures)
        if args.record and os.path.exists(record):
            import shutil

            from weldseam.fileio import atomic_path

            with atomic_path(args.record) as out:
                shutil.copyfile(record, out)
        if args.plot:
            _plot(args.plot, record)
    return 0


class _Watcher(threading.Thread):
    """Stops the run once the scorer says the trace is done; a progress line on a terminal."""

    def __init__(self, sup, progress: bool):
        super().__init__(name="track-watch", daemon=True)
        self.sup, self.progress = sup, progress
        self._stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        while not self._stop.wait(0.25):
            node = self.sup.stats.nodes.get("score")
            tracking = (node.extra.get("tracking") if node else None) or {}
            if self.progress:
                rms = tracking.get("rms_mm")
                sys.stderr.write(f"\r{time.monotonic() - self.t0:5.0f} s  robot {tracking.get('phase', '?'):8s}  "
                                 f"samples {tracking.get('samples', 0):5d}  "
                                 f"rms {'-' if rms is None else f'{rms:.2f} mm':>9s}   ")
                sys.stderr.flush()
            if tracking.get("done"):
                self.sup.request_stop()
                break

    def stop(self) -> None:
        self._stop.set()
        if self.progress:
            sys.stderr.write("\n")


def track_figures(summary: dict[str, Any], args: argparse.Namespace, calibration: str) -> dict[str, Any]:
    """The contract's figures (and more) from a run summary."""
    import platform

    nodes = summary.get("nodes", {})
    tracking = summary.get("tracking") or {}
    camera, seam = nodes.get("camera", {}), nodes.get("seam", {})
    frames = int(camera.get("sent", {}).get("frame", 0))
    seam_in = seam.get("inputs", {}).get("frame", {})
    processed = int(seam_in.get("consumed", 0))
    robot_extra = nodes.get("robot", {}).get("extra", {}).get("robot", {})
    cam_extra = camera.get("extra", {}).get("sim_camera", {})
    return {
        "speed_mm_s": float(args.speed),
        "rms_mm": tracking.get("rms_mm"),
        "max_mm": tracking.get("max_mm"),
        "coverage": tracking.get("coverage"),
        "latency_ms_p50": summary.get("end_to_end_ms_p50"),
        "latency_ms_p99": summary.get("end_to_end_ms_p99"),
        "frames": frames,
        "dropped": max(0, frames - processed),
        # more figures
        "seams": summary.get("seams"),
        "commands": summary.get("commands"),
        "samples": tracking.get("samples", 0),
        "seam_rms_mm": tracking.get("seam_rms_mm"),
        "seam_max_mm": tracking.get("seam_max_mm"),
        "measured_speed_mm_s": tracking.get("speed_mm_s"),
        "weld_speed_mm_s": float(args.weld_speed),
        "traces_done": robot_extra.get("traces_done", tracking.get("traces_done")),
        "robot_phase": robot_extra.get("phase", tracking.get("phase")),
        "robot_fault": robot_extra.get("fault"),
        "seam_latency_ms_p50": seam.get("latency_ms_p50"),
        "seam_rate_hz": seam.get("rate_hz"),
        "camera_rate_hz": camera.get("rate_hz"),
        "camera_skipped": cam_extra.get("skipped"),
        "render_ms_p50": cam_extra.get("render_ms_p50"),
        "duration_s": summary.get("duration_s"),
        "family": args.family,
        "seed": args.seed,
        "fps": float(args.fps),
        "mode": "inproc" if args.inproc else "processes",
        "calibration": calibration,
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                    "python": platform.python_version()},
    }


def format_table(f: dict[str, Any]) -> str:
    def num(v: Any, unit: str = "", digits: int = 2) -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-"
        return f"{v:.{digits}f}{unit}" if isinstance(v, float) else f"{v}{unit}"

    rows = [
        ("workpiece speed", num(f["speed_mm_s"], " mm/s", 1) + (f"  (measured {num(f['measured_speed_mm_s'], ' mm/s', 1)})"
                                                                 if f["speed_mm_s"] else "")),
        ("torch vs true seam: rms", num(f["rms_mm"], " mm")),
        ("torch vs true seam: max", num(f["max_mm"], " mm")),
        ("coverage (seen seam traced within 2 mm)", num(None if f["coverage"] is None else 100 * f["coverage"], " %", 0)),
        ("trace samples", num(f["samples"])),
        ("measured seams vs true seam: rms / max", f"{num(f['seam_rms_mm'], ' mm')} / {num(f['seam_max_mm'], ' mm')}"),
        ("latency frame -> robot command: p50", num(f["latency_ms_p50"], " ms", 1)),
        ("latency frame -> robot command: p99", num(f["latency_ms_p99"], " ms", 1)),
        ("frames (camera)", f"{f['frames']}  ({num(f['camera_rate_hz'], ' Hz', 1)} of {num(f['fps'], ' Hz', 0)})"),
        ("frames dropped by the seam node", num(f["dropped"])),
        ("seams / robot commands", f"{num(f['seams'])} / {num(f['commands'])}"),
        ("robot", f"{f['robot_phase']}, {num(f['traces_done'])} trace(s)"
                  + (f", fault: {f['robot_fault']}" if f["robot_fault"] else "")),
        ("run", f"{num(f['duration_s'], ' s', 1)}, {f['mode']}, {f['family']} seed {f['seed']}"),
    ]
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{name.ljust(width)}  {value}" for name, value in rows)


def _plot(path: str, record: str) -> None:
    from weldseam.errors import WeldseamError
    from weldseam.nodes.track_score import load_record
    from weldseam.robot.track import write_track_png

    if not os.path.exists(record):
        raise WeldseamError("no tracking record was written (the scorer did not stop cleanly): no plot")
    stamps, tips, truth = load_record(record)
    if not truth.stamps:
        raise WeldseamError("the robot never traced the seam: nothing to plot")
    import numpy as np

    with np.load(record) as z:
        seen = z["seen"].astype(bool)
    write_track_png(path, stamps, tips, _dense(_seen_arc(truth, seen), stamps))


def _dense(truth, stamps):
    """The truth at every tip sample's instant (a moving workpiece: the tip is placed with the
    workpiece pose of its own instant, translation interpolated, not that of the nearest frame)."""
    import numpy as np

    from weldseam.robot.track import SeamTruthTrack

    if len(truth.stamps) < 2:
        return truth
    out = SeamTruthTrack()
    st = np.asarray(truth.stamps, dtype=np.int64)
    for t in np.unique(np.asarray(stamps, dtype=np.int64)):
        j = int(np.clip(np.searchsorted(st, t), 1, len(st) - 1))
        f = float(np.clip((t - st[j - 1]) / max(st[j] - st[j - 1], 1), 0.0, 1.0))
        wp = (truth.to_workpiece[j - 1] if f < 0.5 else truth.to_workpiece[j]).copy()
        wp[:3, 3] = (1 - f) * truth.to_workpiece[j - 1][:3, 3] + f * truth.to_workpiece[j][:3, 3]
        out.add(int(t), truth.at(int(t)), wp)
    return out


def _seen_arc(truth, seen, margin: int = 10):
    """The truth restricted to the part of the seam the camera saw (a closed seam's far side
    would lie under the near one in a top view), rolled so that the arc is contiguous."""
    import numpy as np

    from weldseam.robot.track import SeamTruthTrack

    n = len(seen)
    if n == 0 or not seen.any() or seen.all():
        return truth
    # start just after the longest unseen run (circularly), keep the seen samples and a margin
    unseen = ~seen
    best, best_end, run = 0, 0, 0
    for i in range(2 * n):
        run = run + 1 if unseen[i % n] else 0
        if run > best:
            best, best_end = min(run, n), i % n
    order = (np.arange(n) + best_end + 1) % n
    keep = order[np.flatnonzero(seen[order])]
    lo = int(np.flatnonzero(seen[order])[0]) - margin
    hi = int(np.flatnonzero(seen[order])[-1]) + margin
    idx = order[max(0, lo):min(n, hi + 1)] if len(keep) else order
    out = SeamTruthTrack()
    for t, line, wp in zip(truth.stamps, truth.lines, truth.to_workpiece):
        out.add(t, line[idx], wp)
    return out
