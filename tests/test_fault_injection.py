"""Fault injection: kill -9 and SIGSTOP each node of a cell shaped like the default one, then
restart its router; the arm holds (or the controller's watchdog stops it) and the cell recovers.

The cell is the default cell's graph (camera -> seam -> calib -> robot -> score) with light
stand-ins for the camera, the seam pipeline and the calibration, so that a process starts in
a second or two; the robot node is the real one, driving the simulated Trio controller over
Modbus TCP (served by this test process, so the arm outlives the robot node and the test sees
it directly). Everything goes through a real Zenoh router on 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import pytest

from graph_support import client_session, free_port, start_router, unique_prefix, wait_until, weldseam_graph

RELIABLE_INPUTS = {("calib", "in"), ("robot", "seam_robot"), ("robot", "command"), ("score", "in")}
TRACKING = ("approach", "descend", "trace")


class _Probe:
    """What the test sees of the cell over Zenoh: the robot's state and every stats report."""

    def __init__(self, endpoint: str, prefix: str):
        from weldseam.graph.message import decode

        self.lock = threading.Lock()
        self.states: list[tuple[float, dict]] = []
        self.stats: dict[str, dict] = {}
        self.session = client_session(endpoint)

        def on_state(sample):
            meta = dict(decode(sample.payload.to_bytes()).meta)
            with self.lock:
                self.states.append((time.monotonic(), meta))
                del self.states[:-2000]

        def on_stats(sample):
            snap = json.loads(sample.payload.to_bytes())
            with self.lock:
                self.stats[f"{snap.get('node')}:{snap.get('instance')}"] = snap

        self.beat_pid: dict[str, int] = {}

        def on_beat(sample):
            beat = json.loads(sample.payload.to_bytes())
            with self.lock:
                self.beat_pid[str(beat.get("node"))] = int(beat.get("pid", 0))

        self.subs = [self.session.declare_subscriber(f"{prefix}/robot/state", on_state),
                     self.session.declare_subscriber(f"{prefix}/_stats/*", on_stats),
                     self.session.declare_subscriber(f"{prefix}/_hb/*", on_beat)]
        self.command_pub = self.session.declare_publisher(f"{prefix}/robot/command")

    def meta(self) -> dict:
        with self.lock:
            return dict(self.states[-1][1]) if self.states else {}

    def since(self, t: float) -> list[dict]:
        with self.lock:
            return [m for ts, m in self.states if ts >= t]

    def command(self, cmd: str) -> None:
        from weldseam.graph import Message
        from weldseam.graph.message import encode

        self.command_pub.put(encode(Message("weldseam/command", meta={"command": cmd})))

    def reliable_gaps(self) -> dict[str, int]:
        with self.lock:
            snaps = list(self.stats.values())
        out: dict[str, int] = {}
        for snap in snaps:
            for port, counts in snap.get("inputs", {}).items():
                if (snap.get("node"), port) in RELIABLE_INPUTS:
                    key = f"{snap['node']}/{port}"
                    out[key] = out.get(key, 0) + int(counts.get("gaps", 0))
        return out

    def close(self):
        import zenoh

        for s in self.subs:
            try:
                s.undeclare()
            except zenoh.ZError:
                pass                # already gone with the router
        self.session.close()


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    from weldseam.robot.trio.server import TrioSimServer

    tmp = tmp_path_factory.mktemp("faults")
    port, trio = free_port(), free_port()
    prefix = unique_prefix("faults")
    graph = tmp / "cell.toml"
    graph.write_text(f"""
[graph]
name = "faults"
prefix = "{prefix}"
heartbeat_s = 0.02
stale_periods = 4
hang_periods = 50

[zenoh]
mode = "client"
connect = ["tcp/127.0.0.1:{port}"]

[[nodes]]
name = "camera"
node = "synthetic_source"
params = {{ payload = "small", rate_hz = 10 }}

[[nodes]]
name = "seam"
node = "liveness_nodes:SeamOnFrames"
inputs.frame = "camera/frame"

[[nodes]]
name = "calib"
node = "relay"
inputs.in = {{ from = "seam/seam", qos = "reliable" }}
outputs.out = {{ qos = "reliable" }}

[[nodes]]
name = "robot"
node = "robot"
params = {{ controller = "trio-modbus://127.0.0.1:{trio}", mode = "track", speed = 0.02, torch = "fixed", repeat = true }}
inputs.seam_robot = "calib/out"
inputs.command = {{ key = "{prefix}/robot/command", external = true }}

[[nodes]]
name = "score"
node = "sink"
inputs.in = "robot/command_out"
""")
    server = TrioSimServer(port=trio).start()
    router = start_router(port)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent),
                                                       os.environ.get("PYTHONPATH", "")]))
    run = weldseam_graph("run", graph, "--json", tmp / "summary.json", "--quiet", env=env)
    probe = _Probe(f"tcp/127.0.0.1:{port}", prefix)
    state = {"router": router, "probe": probe}
    try:
        _until(run, lambda: probe.meta().get("phase") in TRACKING, 90, "the robot to trace")
        yield {"run": run, "server": server, "port": port, "prefix": prefix, "state": state,
               "summary": tmp / "summary.json"}
    finally:
        state["probe"].close()
        run.terminate()
        state["router"].terminate()
        server.stop()


def _until(run, predicate, timeout: float, what: str) -> None:
    """wait_until, with the cell's last log lines (as they are at the timeout) when it fails."""
    try:
        wait_until(predicate, timeout, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n" + "\n".join(run.err[-40:])) from None


def _pid(run, process: str) -> int:
    return int(re.findall(rf"started process '{process}' \(pid (\d+)\)", "\n".join(run.err))[-1])


def _starts(run, process: str) -> int:
    return len(re.findall(rf"started process '{process}' \(pid", "\n".join(run.err)))


def _arm(server):
    with server.lock:
        return server.arm.snapshot(0)


def _wait_tracking(cell, timeout: float = 90.0, node: str | None = None) -> None:
    """Until the robot traces with most of the seam ahead (resuming it after a controller fault),
    and ``node``'s newest process is up (beating), so the fault hits a running node."""
    probe = cell["state"]["probe"]
    if node is not None:
        _until(cell["run"], lambda: probe.beat_pid.get(node) == _pid(cell["run"], node), 60, f"{node} to beat")
    last_resume = [0.0]

    def ready():
        m = probe.meta()
        if m.get("phase") == "stopped" and time.monotonic() - last_resume[0] > 1.0:
            probe.command("resume")        # a controller fault needs the operator's resume
            last_resume[0] = time.monotonic()
        return m.get("phase") == "trace" and float(m.get("progress", 1.0)) < 0.5

    _until(cell["run"], ready, timeout, "the robot to trace the seam")


def _fault_cleared(run, server) -> None:
    """The trace goes on with no fault left on the controller. A hold's own stop ("stop requested")
    may be set at the instant we look: a seam late by more than seam_timeout holds the arm again
    while the restarted node warms up, and the next fresh seam resets it."""
    assert _arm(server).fault in (None, "stop requested"), _arm(server).fault
    _until(run, lambda: _arm(server).fault is None, 15, "the controller's stop to be reset as the trace goes on")


UPSTREAM = ["camera", "seam", "calib"]


@pytest.mark.parametrize("how", ["kill -9", "SIGSTOP"])
@pytest.mark.parametrize("node", UPSTREAM)
def test_the_arm_holds_when_a_node_feeding_the_robot_dies_or_hangs_and_continues_after_the_restart(cell, node, how):
    run, server, probe = cell["run"], cell["server"], cell["state"]["probe"]
    _wait_tracking(cell, node=node)
    starts = _starts(run, node)
    t = time.monotonic()
    os.kill(_pid(run, node), signal.SIGKILL if how == "kill -9" else signal.SIGSTOP)
    wait_until(lambda: any(m.get("phase") == "held" for m in probe.since(t)), 10, f"the robot to hold ({node})")
    held = next(m for m in probe.since(t) if m.get("phase") == "held")
    assert held["fault"] and (f"'{node}'" in held["fault"] or "no fresh seam" in held["fault"]), held["fault"]
    wait_until(lambda: not _arm(server).moving or probe.meta().get("phase") != "held", 5, "the arm to come to rest")
    if probe.meta().get("phase") == "held":
        assert not _arm(server).moving
    # the supervisor restarts the node (a hung one after hang_periods); fresh seams end the hold
    _until(run, lambda: _starts(run, node) > starts, 30, f"the supervisor to restart {node}")
    _until(run, lambda: any(m.get("phase") in TRACKING for m in probe.since(time.monotonic() - 0.5)), 90,
           "the trace to continue")
    _fault_cleared(run, server)


@pytest.mark.parametrize("how", ["kill -9", "SIGSTOP"])
def test_the_arm_comes_to_rest_when_the_robot_node_dies_or_hangs_and_the_restarted_node_goes_on(cell, how):
    """Nobody feeds the controller any more: it runs out of the moves it has (``horizon``, 0.3 s
    of motion) or its comms watchdog stops the axes (500 ms without a PC heartbeat), whichever
    comes first; it never runs on."""
    run, server = cell["run"], cell["server"]
    _wait_tracking(cell, node="robot")
    starts = _starts(run, "robot")
    _until(run, lambda: _arm(server).moving, 10, "the arm to move")
    os.kill(_pid(run, "robot"), signal.SIGKILL if how == "kill -9" else signal.SIGSTOP)
    wait_until(lambda: not _arm(server).moving, 10, "the arm to come to rest without its robot node")
    if _starts(run, "robot") == starts:
        at = _arm(server).position
        time.sleep(0.3)
        if _starts(run, "robot") == starts:
            assert not _arm(server).moving and float(abs(_arm(server).position - at).max()) < 1e-4
    fault = _arm(server).fault
    assert fault is None or "heartbeat" in fault.lower() or "watchdog" in fault.lower(), fault
    _until(run, lambda: _starts(run, "robot") > starts, 30, "the supervisor to restart the robot node")
    _wait_tracking(cell)     # the restarted node connects and traces (after a watchdog stop: on resume)
    _fault_cleared(run, server)


@pytest.mark.parametrize("how", ["kill -9", "SIGSTOP"])
def test_a_dead_or_hung_consumer_of_the_robot_does_not_stop_it(cell, how):
    run, server, probe = cell["run"], cell["server"], cell["state"]["probe"]
    _wait_tracking(cell, node="score")
    starts = _starts(run, "score")
    t = time.monotonic()
    os.kill(_pid(run, "score"), signal.SIGKILL if how == "kill -9" else signal.SIGSTOP)
    _until(run, lambda: _starts(run, "score") > starts, 30, "the supervisor to restart the score node")
    assert not any(m.get("phase") == "stopped" for m in probe.since(t))
    assert _arm(server).fault in (None, "stop requested"), _arm(server).fault   # at most a hold's stop
    wait_until(lambda: probe.meta().get("phase") in TRACKING + ("idle", "retreat"), 30, "the robot to go on")


def test_no_reliable_message_is_lost_between_live_nodes(cell):
    """Every injection above killed or hung one end of a link; a reliable link between two
    processes that stayed up (a new instance starts its own count) has no sequence gap."""
    probe = cell["state"]["probe"]
    time.sleep(1.5)     # one more stats period
    gaps = probe.reliable_gaps()
    assert {"calib/in", "robot/seam_robot", "score/in"} <= set(gaps), gaps
    assert sum(gaps.values()) == 0, gaps


def test_a_router_restart_holds_the_arm_and_the_cell_goes_on(cell):
    run, server = cell["run"], cell["server"]
    _wait_tracking(cell)
    pids = len(run.child_pids())
    cell["state"]["probe"].close()
    cell["state"]["router"].terminate()
    # no seams and no heartbeats cross: the robot holds (its controller link is direct Modbus TCP)
    wait_until(lambda: not _arm(server).moving, 10, "the arm to hold while the router is down")
    time.sleep(0.5)
    # held: the robot's own stop ("stop requested"), not the comms watchdog
    assert not _arm(server).moving and _arm(server).fault in (None, "stop requested"), _arm(server).fault
    cell["state"]["router"] = start_router(cell["port"])
    cell["state"]["probe"] = _Probe(f"tcp/127.0.0.1:{cell['port']}", cell["prefix"])
    _wait_tracking(cell, 90)
    assert len(run.child_pids()) == pids, "a router restart must not restart healthy nodes"
    _fault_cleared(run, server)
