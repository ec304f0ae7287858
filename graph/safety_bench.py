"""``weldseam bench safety``: how fast the arm stops when the seam is lost, and the Modbus surface.

Two measurements, one JSON object:

- ``stop``: the bundled default cell (or ``--graph``) runs under the supervisor in this
  process; while the robot traces, the seam node's process is killed (``kill -9``) or
  hung (``SIGSTOP``), alternately, ``--injections`` times. Per injection: the time from
  the last seam the robot received (``seam_robot`` arrival) to the robot's stop
  (``held_at_ns`` in its state: when it sent the controller its stop), the time from the
  injection to the stop, and why it stopped (the supervisor's death/hang report or
  ``seam_timeout``). Then it waits for the supervisor's restart and for the robot to
  trace again (``start`` when the trace had ended) before the next injection.
- ``modbus``: ``--modbus-sequences`` random register-write sequences
  (:func:`weldseam.robot.modbus_surface.random_sequence`) against the simulated Trio
  controller over Modbus TCP on 127.0.0.1; counts blocks accepted with a target outside
  the workspace box and servo periods with the tip outside it (both must be 0).

``main(argv)`` is what ``weldseam bench safety`` calls. Not a test: figures only.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import sys
import threading
import time
from typing import Any, Sequence

import numpy as np

_BOX_LO = np.array([0.15, -0.45, -0.10])   # the default workspace, written out (what the property is about)
_BOX_HI = np.array([0.80, 0.45, 0.50])


def build_parser(prog: str = "weldseam bench safety") -> argparse.ArgumentParser:
    from weldseam.command import ArgumentParser

    p = ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="OUT", help="write the figures as one JSON object to OUT")
    p.add_argument("--graph", metavar="GRAPH.toml", help="cell to inject faults into (default: the bundled cell)")
    p.add_argument("--node", default="seam", help="node whose process is killed / hung (default seam)")
    p.add_argument("--injections", type=int, default=40, metavar="N",
                   help="faults injected, kill -9 and SIGSTOP alternately (default 40: 20 of each)")
    p.add_argument("--clean", type=float, default=120.0, metavar="S",
                   help="first trace S seconds without faults: seam intervals, heartbeat gaps, false holds "
                        "(default 120; 0 skips)")
    p.add_argument("--modbus-sequences", type=int, default=10_000, metavar="N",
                   help="random register-write sequences (default 10000; 0 skips)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sequences and injection times")
    return p


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


# -- Modbus surface -------------------------------------------------------------------------

def bench_modbus(n: int, seed: int, progress=None) -> dict[str, Any]:
    from weldseam.robot.modbus_surface import ModbusSurface, random_sequence
    from weldseam.robot.trio import registers as R

    rng = np.random.default_rng(seed)
    counts = {"accepted": 0, "accepted_outside_box": 0, "refused": 0, "periods_outside_box": 0}
    codes: dict[int, int] = {}

    def on_scan(tip, acked):
        if np.any(tip < _BOX_LO - 1e-6) or np.any(tip > _BOX_HI + 1e-6):
            counts["periods_outside_box"] += 1
        for _, code, target in acked:
            codes[code] = codes.get(code, 0) + 1
            if code == R.ACK_OK:
                counts["accepted"] += 1
                if not (np.all(np.isfinite(target)) and np.all(target >= _BOX_LO - 1e-6)
                        and np.all(target <= _BOX_HI + 1e-6)):
                    counts["accepted_outside_box"] += 1
            else:
                counts["refused"] += 1

    t0 = time.monotonic()
    with ModbusSurface() as surface:
        for i in range(n):
            surface.run_sequence(random_sequence(rng), on_scan, settle_scans=40)
            if progress and (i + 1) % 1000 == 0:
                progress(f"modbus: {i + 1}/{n} sequences, {counts['accepted_outside_box']} accepted outside the box")
        return {"sequences": surface.sequences, "writes": surface.writes, "writes_refused": surface.writes_refused,
                "servo_periods": surface.scans, "blocks_accepted": counts["accepted"],
                "blocks_refused": counts["refused"], "ack_codes": {str(k): v for k, v in sorted(codes.items())},
                "accepted_outside_box": counts["accepted_outside_box"],
                "periods_outside_box": counts["periods_outside_box"], "seconds": round(time.monotonic() - t0, 1)}


# -- stop latency -----------------------------------------------------------------------------

class _CellProbe:
    """Subscribes (on the supervisor's own session) to what the robot receives and reports."""

    def __init__(self, session, graph, robot: str = "robot"):
        from weldseam.graph.message import decode

        self.lock = threading.Lock()
        self.seam_arrivals: list[int] = []
        self.beats: dict[str, list[int]] = {}
        self.hold_events: list[tuple[int, str]] = []
        self.state: dict[str, Any] = {}
        spec = graph.nodes[robot]
        seam_key = spec.inputs["seam_robot"].key
        state_key = spec.outputs["state"].key
        self.command_key = spec.inputs["command"].key

        def on_seam(sample):
            with self.lock:
                self.seam_arrivals.append(time.time_ns())

        def on_state(sample):
            try:
                msg = decode(sample.payload.to_bytes())
            except Exception:
                return
            with self.lock:
                if int(msg.meta.get("holds", 0)) > int(self.state.get("holds", 0)):
                    self.hold_events.append((time.time_ns(), str(msg.meta.get("fault"))))
                self.state = dict(msg.meta)

        def on_beat(sample):
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            with self.lock:
                self.beats.setdefault(name, []).append(time.time_ns())

        self.session = session
        self.subs = [session.declare_subscriber(seam_key, on_seam), session.declare_subscriber(state_key, on_state),
                     session.declare_subscriber(f"{graph.heartbeat_key}/*", on_beat)]

    def meta(self) -> dict[str, Any]:
        with self.lock:
            return dict(self.state)

    def last_seam_before(self, t_ns: int) -> int | None:
        with self.lock:
            before = [t for t in self.seam_arrivals if t <= t_ns]
        return before[-1] if before else None

    def seams_since(self, t_ns: int) -> int:
        with self.lock:
            return sum(t > t_ns for t in self.seam_arrivals)

    def command(self, cmd: str) -> None:
        from weldseam.graph import Message
        from weldseam.graph.message import encode

        self.session.put(self.command_key, encode(Message("weldseam/command", meta={"command": cmd})))

    def close(self):
        for s in self.subs:
            s.undeclare()


def _wait(pred, timeout: float, step: float = 0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(step)
    return None


_TIMEOUTS_S = (0.10, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50)
_STALE_MS = (40, 60, 80, 100, 150, 200)


def _clean_phase(probe, graph, seconds: float, progress=None) -> dict[str, Any]:
    """Trace for ``seconds`` without faults: how often each seam timeout or heartbeat limit would
    fire on the intervals measured here (false holds), and the holds the robot really made."""
    def keep_tracing():
        m = probe.meta()
        if m.get("phase") == "idle" and m.get("traces_done", 0) >= 1:
            probe.command("start")
            time.sleep(0.3)
        return m

    _wait(lambda: keep_tracing().get("phase") == "trace", 180)
    t0 = time.time_ns()
    holds0 = probe.meta().get("holds", 0)
    tracking_s = 0.0
    last = time.monotonic()
    while (time.time_ns() - t0) / 1e9 < seconds:
        m = keep_tracing()
        now = time.monotonic()
        if m.get("phase") in ("approach", "descend", "trace", "held"):
            tracking_s += now - last
        last = now
        time.sleep(0.05)
    t1 = time.time_ns()
    with probe.lock:
        seams = [t for t in probe.seam_arrivals if t0 <= t <= t1]
        beats = {n: [t for t in v if t0 <= t <= t1] for n, v in probe.beats.items()}
        holds = [(t, why) for t, why in probe.hold_events if t0 <= t <= t1]
    minutes = (t1 - t0) / 60e9
    iv = np.diff(np.asarray(seams, dtype=np.float64)) / 1e6 if len(seams) > 1 else np.zeros(0)
    upstream = sorted(graph.upstream("robot"))
    gaps = {n: np.diff(np.asarray(beats.get(n, []), dtype=np.float64)) / 1e6 for n in upstream}

    def pcts(a):
        return {f"p{q}": (float(np.percentile(a, q)) if len(a) else None) for q in (50, 90, 99)} | \
            {"max": float(a.max()) if len(a) else None, "n": int(len(a))}

    out = {
        "seconds": round((t1 - t0) / 1e9, 1), "tracking_s": round(tracking_s, 1),
        "seam_interval_ms": pcts(iv),
        "heartbeat_gap_ms": {n: pcts(g) for n, g in gaps.items()},
        # each seam interval longer than T would have been one hold (a timeout fires once per gap)
        "seam_timeout_false_holds_per_min": {f"{t:.2f}": round(float(np.sum(iv > t * 1e3)) / minutes, 2)
                                             for t in _TIMEOUTS_S},
        # each heartbeat gap longer than L on any node feeding the robot: one hold
        "stale_false_holds_per_min": {str(ms): round(sum(float(np.sum(g > ms)) for g in gaps.values()) / minutes, 2)
                                      for ms in _STALE_MS},
        "robot_holds": int(probe.meta().get("holds", 0)) - int(holds0),
        "robot_holds_per_min": round((int(probe.meta().get("holds", 0)) - int(holds0)) / minutes, 2),
        "robot_hold_reasons": _reasons(holds),
    }
    if progress:
        progress(f"clean phase: {out['robot_holds']} holds in {out['seconds']} s, seam interval "
                 f"p50 {out['seam_interval_ms']['p50']} ms p99 {out['seam_interval_ms']['p99']} ms")
    return out


def _reasons(holds: list[tuple[int, str]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for _, why in holds:
        key = "no heartbeat" if "no heartbeat" in why else "died / hung (supervisor)" if "reported down" in why \
            else "seam_timeout" if "no fresh seam" in why else why
        out[key] = out.get(key, 0) + 1
    return out


def bench_stop(graph_path: str | None, node: str, injections: int, seed: int, progress=None,
               clean_s: float = 0.0) -> dict[str, Any]:
    from weldseam.graph._graphfile import load_graph
    from weldseam.graph._supervisor import Supervisor

    if graph_path is None:
        from importlib import resources

        graph_path = str(resources.files("weldseam.graph").joinpath("cells/default.toml"))
    graph = load_graph(graph_path)
    pids: dict[str, int] = {}
    lines: list[str] = []

    def log(text: str) -> None:
        lines.append(text)
        m = re.search(r"started process '([^']+)' \(pid (\d+)\)", text)
        if m:
            pids[m.group(1)] = int(m.group(2))
        if progress and ("died" in text or "hung" in text):
            progress(f"supervisor: {text}")

    process = graph.nodes[node].process
    sup = Supervisor(graph, out=open(os.devnull, "w"), log=log, quiet=True)
    runner = threading.Thread(target=sup.run, name="supervisor", daemon=True)
    runner.start()
    rng = random.Random(seed)
    rows: list[dict[str, Any]] = []
    probe = None
    clean, faults = None, []
    try:
        if not _wait(lambda: sup.session is not None, 30):
            raise RuntimeError("the supervisor did not start")
        probe = _CellProbe(sup.session, graph)
        clean = _clean_phase(probe, graph, clean_s, progress) if clean_s > 0 else None
        for i in range(injections):
            how = "kill -9" if i % 2 == 0 else "SIGSTOP"

            def tracing():
                m = probe.meta()
                if m.get("phase") == "idle" and m.get("traces_done", 0) >= 1:
                    probe.command("start")
                    time.sleep(0.3)
                elif m.get("phase") == "stopped":          # a fault (not a hold): the operator's resume
                    faults.append(str(m.get("fault")))
                    probe.command("resume")
                    time.sleep(0.3)
                return m.get("phase") == "trace" and m.get("moving")

            # inject only while a good part of the trace is still ahead (a trace that ends by
            # itself in the meantime would be no stop to measure)
            for _attempt in range(20):
                if not _wait(tracing, 180):
                    break
                time.sleep(rng.uniform(0.3, 1.5))
                m = probe.meta()
                if m.get("phase") == "trace" and m.get("moving") and float(m.get("progress", 1.0)) < 0.7:
                    break
            else:
                m = {}
            if not (m.get("phase") == "trace" and m.get("moving")):
                rows.append({"injection": how, "error": "the robot did not trace within 180 s"})
                break
            progress_at = float(m.get("progress", 0.0))
            holds_before = m.get("holds", 0)
            pid = pids[process]
            t_inject = time.time_ns()
            os.kill(pid, signal.SIGKILL if how == "kill -9" else signal.SIGSTOP)
            stopped = _wait(lambda: probe.meta().get("holds", 0) > holds_before, 30, step=0.005)
            m = probe.meta()
            row: dict[str, Any] = {"injection": how, "pid": pid, "progress_at_injection": progress_at}
            if not stopped:
                row["error"] = "the robot did not stop within 30 s"
            else:
                held = int(m["held_at_ns"])
                last = probe.last_seam_before(held)
                fault = str(m.get("fault"))
                row.update({"from_last_seam_ms": None if last is None else (held - last) / 1e6,
                            "from_injection_ms": (held - t_inject) / 1e6,
                            "cause": _reasons([(0, fault)]).popitem()[0], "fault": fault,
                            "seam_timeout_s": m.get("seam_timeout")})
            rows.append(row)
            if progress:
                progress(f"injection {i + 1}/{injections} ({how}): {row}")
            # the supervisor restarts the node; the robot continues once fresh seams arrive
            _wait(lambda: pids.get(process) != pid and probe.seams_since(time.time_ns() - 10**8) > 0, 120)
    finally:
        if probe is not None:
            probe.close()
        sup.request_stop()
        runner.join(30)
    ok = [r for r in rows if "error" not in r]

    def figures(sel):
        last = [r["from_last_seam_ms"] for r in sel if r.get("from_last_seam_ms") is not None]
        inj = [r["from_injection_ms"] for r in sel]
        return {"n": len(sel), "from_last_seam_ms_p50": _pct(last, 50), "from_last_seam_ms_p99": _pct(last, 99),
                "from_last_seam_ms_max": max(last) if last else None,
                "from_injection_ms_p50": _pct(inj, 50), "from_injection_ms_p99": _pct(inj, 99),
                "causes": {c: sum(r["cause"] == c for r in sel) for c in sorted({r["cause"] for r in sel})}}

    params = graph.nodes["robot"].params if "robot" in graph.nodes else {}
    return {"graph": graph_path, "node": node, "seam_timeout_s": params.get("seam_timeout"),
            "seam_periods": params.get("seam_periods", 3.0),
            "heartbeat_s": graph.heartbeat_s, "hang_periods": graph.hang_periods,
            "stale_periods": graph.stale_periods, "clean": clean, "faults_resumed": faults,
            "injections": len(rows), "failed": len(rows) - len(ok), "all": figures(ok),
            "kill_9": figures([r for r in ok if r["injection"] == "kill -9"]),
            "sigstop": figures([r for r in ok if r["injection"] == "SIGSTOP"]), "rows": rows}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(argv or []))
    from weldseam.errors import UsageError

    if args.injections < 0 or args.modbus_sequences < 0 or not args.clean >= 0:
        raise UsageError("--injections, --clean and --modbus-sequences must be >= 0")
    if args.json:
        from weldseam.fileio import check_output_path

        check_output_path(args.json)

    def progress(text: str) -> None:
        sys.stderr.write(f"{time.strftime('%H:%M:%S')} [bench safety] {text}\n")
        sys.stderr.flush()

    result: dict[str, Any] = {"machine": f"{os.cpu_count()} CPUs", "date": time.strftime("%Y-%m-%d")}
    if args.modbus_sequences:
        result["modbus"] = bench_modbus(args.modbus_sequences, args.seed, progress)
    if args.injections:
        result["stop"] = bench_stop(args.graph, args.node, args.injections, args.seed, progress, args.clean)
    summary = {k: v for k, v in result.get("stop", {}).items() if k != "rows"}
    sys.stdout.write(json.dumps({**result, **({"stop": summary} if summary else {})}, indent=2) + "\n")
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, result)
    return 0
