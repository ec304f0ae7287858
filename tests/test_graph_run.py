"""``weldseam run`` with real processes and real Zenoh on 127.0.0.1."""

from __future__ import annotations

import json
import os
import re
import signal
import statistics
import time
from pathlib import Path

import pytest

from graph_support import (CELLS, client_session, free_port, pid_alive, read_jsonl, start_router, unique_prefix,
                           wait_until, weldseam_graph)
from weldseam.graph import Message
from weldseam.graph.message import encode

CONTRACT_NODE_KEYS = {"rate_hz", "latency_ms_p50", "latency_ms_p99", "drops", "restarts"}
CONTRACT_SUMMARY_KEYS = {"duration_s", "nodes", "end_to_end_ms_p50", "end_to_end_ms_p99", "seams", "commands",
                         "tracking"}


def test_router_client_mode_in_order_delivery_malformed_input_and_a_router_restart(tmp_path):
    port = free_port()
    prefix = unique_prefix("router")
    rec, tap = tmp_path / "rec.jsonl", tmp_path / "tap.jsonl"
    graph = tmp_path / "g.toml"
    graph.write_text(f"""
[graph]
name = "routed"
prefix = "{prefix}"

[zenoh]
mode = "client"
connect = ["tcp/127.0.0.1:{port}"]

[[nodes]]
name = "seq"
node = "sequence_source"
params = {{ count = 300, rate_hz = 300 }}

[[nodes]]
name = "relay"
node = "relay"
process = "pair"                # relay and sink share one process (and session)
inputs.in = {{ from = "seq/out", qos = "reliable" }}
outputs.out = {{ qos = "reliable" }}

[[nodes]]
name = "sink"
node = "sink"
process = "pair"
inputs.in = "relay/out"
params = {{ record = "{rec}" }}

[[nodes]]
name = "tap"
node = "sink"
inputs.in = {{ key = "{prefix}/ext/in", external = true }}
params = {{ record = "{tap}" }}
""")
    router = start_router(port)
    run = weldseam_graph("run", graph, "--json", tmp_path / "summary.json", "--quiet")
    session = None
    try:
        wait_until(lambda: len(read_jsonl(rec)) >= 300, 60, "300 messages at the sink")
        session = client_session(f"tcp/127.0.0.1:{port}")
        pub = session.declare_publisher(f"{prefix}/ext/in")
        wait_until(lambda: pub.matching_status.matching, 30, "the tap to subscribe")
        pub.put(b"not a weldseam message")
        pub.put(b"WSM1\x10\x00\x00\x00{\"truncated\":")
        pub.put(encode(Message("weldseam/sequence", meta={"value": 7}))[:40])
        pub.put(encode(Message("weldseam/sequence", seq=0, meta={"value": 42})))
        wait_until(lambda: read_jsonl(tap), 30, "the tap to log the valid message")
        assert run.proc.poll() is None, "the graph died on malformed input"
        session.close()
        session = None

        # The router restarts: the cell's clients reconnect by themselves.
        router.terminate()
        router = start_router(port)
        session = client_session(f"tcp/127.0.0.1:{port}")
        pub = session.declare_publisher(f"{prefix}/ext/in")
        wait_until(lambda: pub.matching_status.matching, 30, "the tap to subscribe again")
        pub.put(encode(Message("weldseam/sequence", seq=1, meta={"value": 43})))
        wait_until(lambda: len(read_jsonl(tap)) == 2, 30, "the tap to log a message after the router restart")
    finally:
        if session is not None:
            session.close()
        rc = run.terminate()
        router.terminate()
    assert rc == 0, "\n".join(run.err[-30:])
    values = [r["value"] for r in read_jsonl(rec)]
    assert values == list(range(300))
    assert [r["value"] for r in read_jsonl(tap)] == [42, 43]
    assert any("malformed" in line for line in run.err)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert CONTRACT_NODE_KEYS <= set(summary["nodes"]["sink"])
    assert summary["nodes"]["sink"]["drops"] == 0
    assert summary["nodes"]["tap"]["malformed"] == 3
    assert summary["nodes"]["tap"]["restarts"] == 0
    assert len(run.child_pids()) == 3  # seq, the relay+sink pair, tap
    assert not any(pid_alive(p) for p in run.child_pids()), "a node process outlived the supervisor"


@pytest.fixture(scope="module")
def local_cell(tmp_path_factory):
    """One peer-mode cell on this host: a reliable chain whose relay we SIGKILL, and a slow consumer."""
    tmp = tmp_path_factory.mktemp("local")
    rec, slow = tmp / "rec.jsonl", tmp / "slow.jsonl"
    graph = tmp / "g.toml"
    graph.write_text(f"""
[graph]
name = "local"
prefix = "{unique_prefix('local')}"

[[nodes]]
name = "seq"
node = "sequence_source"
params = {{ count = 0, rate_hz = 50 }}

[[nodes]]
name = "relay"
node = "relay"
inputs.in = {{ from = "seq/out", qos = "reliable" }}
outputs.out = {{ qos = "reliable" }}

[[nodes]]
name = "sink"
node = "sink"
inputs.in = "relay/out"
params = {{ record = "{rec}" }}

[[nodes]]
name = "camera"
node = "synthetic_source"
params = {{ payload = "small", rate_hz = 100 }}

[[nodes]]
name = "slow"
node = "sink"
inputs.in = {{ from = "camera/frame", qos = "latest" }}
params = {{ record = "{slow}", delay_s = 0.2 }}
""")
    run = weldseam_graph("run", graph, "--json", tmp / "summary.json", "--quiet")
    try:
        wait_until(lambda: len(read_jsonl(rec)) >= 20, 60, "the stream to start")
        relay_pid = int(run.wait_line(r"started process 'relay' \(pid (\d+)\)").group(1))
        os.kill(relay_pid, signal.SIGKILL)
        killed_at = time.time_ns()
        run.wait_line(r"process 'relay' \(relay\) died \(signal 9\); restarting", 30)
        wait_until(lambda: sum(r["t_ns"] > killed_at for r in read_jsonl(rec)) >= 20, 60,
                   "the stream to resume after the restart")
        wait_until(lambda: len(read_jsonl(slow)) >= 10, 60, "the slow consumer")
        # a hung process (SIGSTOP: alive, holding its sockets, doing nothing) is found and restarted too
        pids = [int(m) for m in re.findall(r"started process 'relay' \(pid (\d+)\)", "\n".join(run.err))]
        os.kill(pids[-1], signal.SIGSTOP)
        stopped_at = time.time_ns()
        run.wait_line(r"process 'relay' \(relay\) hung: no heartbeat", 30)
        run.wait_line(r"process 'relay' \(relay\) died \(hung: no heartbeat, killed\); restarting", 30)
        wait_until(lambda: sum(r["t_ns"] > stopped_at for r in read_jsonl(rec)) >= 20, 60,
                   "the stream to resume after the hung relay's restart")
    finally:
        rc = run.terminate()
    return {"rc": rc, "run": run, "rec": read_jsonl(rec), "slow": read_jsonl(slow), "killed_at": killed_at,
            "summary": json.loads((tmp / "summary.json").read_text()), "relay_pid": relay_pid,
            "stopped_at": stopped_at}


def test_a_killed_node_is_restarted_and_the_stream_resumes(local_cell):
    assert local_cell["rc"] == 0
    summary = local_cell["summary"]
    assert summary["nodes"]["relay"]["restarts"] == 2       # killed once, hung once
    assert summary["nodes"]["sink"]["restarts"] == 0
    rec = [r for r in local_cell["rec"] if r["t_ns"] <= local_cell["stopped_at"]]
    after = [r["value"] for r in rec if r["t_ns"] > local_cell["killed_at"]]
    before = [r["value"] for r in rec if r["t_ns"] <= local_cell["killed_at"]]
    assert len(after) >= 20 and after == sorted(after) and after[0] > before[-1]
    # the restarted relay numbers its output from 0 again; the sink takes that as a restart, not a gap.
    # A few messages the killed relay sent just before the signal may still land after killed_at, so
    # the restart is the one place where the numbering falls back, not necessarily the first record.
    seqs = [r["seq"] for r in rec if r["t_ns"] > local_cell["killed_at"]]
    falls = [i for i in range(1, len(seqs)) if seqs[i] < seqs[i - 1]]
    assert len(falls) <= 1, seqs
    assert (seqs[falls[0]] if falls else seqs[0]) < 5, seqs
    resumed = [r["value"] for r in local_cell["rec"] if r["t_ns"] > local_cell["stopped_at"]]
    assert len(resumed) >= 20 and resumed == sorted(resumed)
    run = local_cell["run"]
    assert len(run.child_pids()) == 7  # five processes plus the relay restarted twice
    assert not any(pid_alive(p) for p in run.child_pids()), "a node process outlived the supervisor"


def test_a_slow_consumer_sees_the_latest_frames_not_a_growing_queue(local_cell):
    slow = local_cell["slow"]
    steps = [b["seq"] - a["seq"] for a, b in zip(slow, slow[1:])]
    # 100 Hz in, one frame per 0.2 s taken: a queue would hand over consecutive frames
    assert statistics.median(steps) >= 5, steps
    ages_s = [(r["t_ns"] - r["stamp"]) / 1e9 for r in slow[-5:]]
    assert max(ages_s) < 1.0, ages_s  # a queue would be ~2 s behind by now and growing
    node = local_cell["summary"]["nodes"]["slow"]
    assert node["drops"] > 0 and node["inputs"]["in"]["overwritten"] > 0


def test_a_fatal_configuration_error_stops_the_graph_with_one_line(tmp_path):
    # a model file that exists and is JSON passes the load-time check; what is in it is
    # only found when the node process builds the node
    (tmp_path / "model.json").write_text("{}")
    graph = tmp_path / "g.toml"
    graph.write_text(f"""
[graph]
prefix = "{unique_prefix('fatal')}"

[[nodes]]
name = "camera"
node = "synthetic_source"

[[nodes]]
name = "calib"
node = "calib_transform"
params = {{ model = "$(dirname)/model.json" }}
inputs.seam = "camera/frame"
""")
    run = weldseam_graph("run", graph, "--duration", "30", "--quiet")
    rc = run.wait(60)
    errors = [line for line in run.err if line.startswith("error:")]
    assert rc == 1
    assert errors == [f"error: node 'calib': calib_transform: no valid calibration model: {tmp_path}/model.json: "
                      "not a calibration model (format None, expected 'weldseam/calib-model')"]
    assert not any("restarting in" in line for line in run.err)
    assert not any(pid_alive(p) for p in run.child_pids())


def test_demo_cell_runs_and_writes_the_contract_summary(tmp_path):
    out = tmp_path / "summary.json"
    # Long enough for two stats reports of every node even on a loaded 2-core machine
    # (the rate is measured between reports; node start-up alone can take 2 s there).
    run = weldseam_graph("run", CELLS / "demo.toml", "--duration", "6", "--json", out)
    assert run.wait(60) == 0, "\n".join(run.err[-30:])
    summary = json.loads(out.read_text())
    assert CONTRACT_SUMMARY_KEYS <= set(summary)
    assert set(summary["nodes"]) == {"camera", "relay", "sink"}
    for node in summary["nodes"].values():
        assert CONTRACT_NODE_KEYS <= set(node)
        assert node["rate_hz"] > 5
    assert summary["end_to_end_ms_p50"] > 0
    assert any("rate Hz" in line for line in run.out)  # the periodic / final table


def test_run_without_a_graph_runs_the_bundled_default_cell(tmp_path):
    from weldseam.graph import load_graph
    from weldseam.apps.run import DEFAULT_GRAPH

    out = tmp_path / "summary.json"
    run = weldseam_graph("run", "--inproc", "--duration", "4", "--json", out, "--quiet")
    assert run.wait(120) == 0, "\n".join(run.err[-30:])
    summary = json.loads(out.read_text())
    assert CONTRACT_SUMMARY_KEYS <= set(summary)
    assert set(summary["nodes"]) == set(load_graph(DEFAULT_GRAPH).nodes)
    assert all(CONTRACT_NODE_KEYS <= set(node) for node in summary["nodes"].values())


def test_node_processes_die_with_a_killed_supervisor(tmp_path):
    graph = tmp_path / "g.toml"
    graph.write_text(f"""
[graph]
prefix = "{unique_prefix('orphan')}"

[[nodes]]
name = "camera"
node = "synthetic_source"
params = {{ payload = "small", rate_hz = 20 }}

[[nodes]]
name = "sink"
node = "sink"
inputs.in = "camera/frame"
""")
    run = weldseam_graph("run", graph, "--quiet")
    try:
        wait_until(lambda: len(run.child_pids()) == 2, 60, "both node processes")
        pids = run.child_pids()
        time.sleep(0.5)
        assert all(pid_alive(p) for p in pids)
    finally:
        run.kill()  # SIGKILL: the supervisor gets no chance to stop its children itself
    try:
        wait_until(lambda: not any(pid_alive(p) for p in pids), 20, "the node processes to exit")
    except AssertionError:
        left = [p for p in pids if pid_alive(p)]
        for p in left:
            os.kill(p, signal.SIGKILL)
        raise AssertionError(f"node processes {left} outlived the supervisor:\n" + "\n".join(run.err[-30:]))


def test_robot_holds_at_once_when_its_seam_source_is_killed_and_continues_on_fresh_seams(tmp_path):
    """The supervisor's death report stops the arm long before seam_timeout (set to 30 s here)."""
    graph = tmp_path / "g.toml"
    graph.write_text(f"""
[graph]
name = "hold"
prefix = "{unique_prefix('hold')}"

[[nodes]]
name = "src"
node = "liveness_nodes:StraightSeamSource"

[[nodes]]
name = "robot"
node = "robot"
params = {{ controller = "sim", mode = "track", speed = 0.01, seam_timeout = 30.0, seam_periods = 100.0, torch = "fixed" }}
inputs.seam_robot = "src/seam"
inputs.command = {{ key = "{unique_prefix('hold')}/command", external = true }}
""")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(Path(__file__).parent),
                                                       os.environ.get("PYTHONPATH", "")]))
    run = weldseam_graph("run", graph, "--quiet", env=env)
    try:
        run.wait_line(r"\[robot\] phase \w+ -> trace", 60)
        src_pid = int(run.wait_line(r"started process 'src' \(pid (\d+)\)").group(1))
        os.kill(src_pid, signal.SIGKILL)
        held = run.wait_line(r"\[robot\] phase trace -> held: (.*)", 20).group(1)
        assert "reported down" in held and "'src'" in held
        # the restarted source's seams are fresh: the trace continues and finishes
        run.wait_line(r"\[robot\] phase held -> trace", 60)
        run.wait_line(r"\[robot\] phase trace -> (retreat|idle)", 60)
    finally:
        run.terminate()
