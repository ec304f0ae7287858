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
    p.add_argument("--injections", type=int, default=20, metavar="N", help="faults injected (default 20)")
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
                self.state = dict(msg.meta)

        self.session = session
        self.subs = [session.declare_subscriber(seam_key, on_seam), session.declare_subscriber(state_key, on_state)]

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


def bench_stop(graph_path: str | None, node: str, injections: int, seed: int, progress=None) -> dict[str, Any]:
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
    try:
        if not _wait(lambda: sup.session is not None, 30):
            raise RuntimeError("the supervisor did not start")
        probe = _CellProbe(sup.session, graph)
        for i in range(injections):
            how = "kill -9" if i % 2 == 0 else "SIGSTOP"

            def tracing():
                m = probe.meta()
                if m.get("phase") == "idle" and m.get("traces_done", 0) >= 1:
                    probe.command("start")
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
                row.update({"from_last_seam_ms": None if last is None else (held - last) / 1e6,
                            "from_injection_ms": (held - t_inject) / 1e6,
                            "cause": "reported down" if "reported down" in str(m.get("fault")) else "seam_timeout",
                            "fault": m.get("fault")})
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

    seam_timeout = graph.nodes["robot"].params.get("seam_timeout") if "robot" in graph.nodes else None
    return {"graph": graph_path, "node": node, "seam_timeout_s": seam_timeout,
            "heartbeat_s": graph.heartbeat_s, "hang_periods": graph.hang_periods,
            "injections": len(rows), "failed": len(rows) - len(ok), "all": figures(ok),
            "kill_9": figures([r for r in ok if r["injection"] == "kill -9"]),
            "sigstop": figures([r for r in ok if r["injection"] == "SIGSTOP"]), "rows": rows}


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(argv or []))
    from weldseam.errors import UsageError

    if args.injections < 0 or args.modbus_sequences < 0:
        raise UsageError("--injections and --modbus-sequences must be >= 0")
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
        result["stop"] = bench_stop(args.graph, args.node, args.injections, args.seed, progress)
    summary = {k: v for k, v in result.get("stop", {}).items() if k != "rows"}
    sys.stdout.write(json.dumps({**result, **({"stop": summary} if summary else {})}, indent=2) + "\n")
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, result)
    return 0
