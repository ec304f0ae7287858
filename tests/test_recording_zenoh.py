"""Record and replay through real Zenoh sessions on 127.0.0.1, with the CLI a user runs."""

from __future__ import annotations

import queue
import shlex
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from _recording_helpers import cli, depth_frame, free_port, read_line_starting, seam_message, wait_for, zenoh_config
from helpers import run_cli
from weldseam.graph.message import encode
from weldseam.recording.reader import Recording
from weldseam.recording.replay import ReplayOptions, Replayer, paced

CELL = "t1"


@pytest.fixture()
def hub():
    """A Zenoh session listening on a free loopback port; the tools under test connect to it."""
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(zenoh_config(listen=endpoint))
    yield session, endpoint
    session.close()


def start_recorder(out, endpoint, *extra):
    proc = subprocess.Popen([sys.executable, "-m", "weldseam", "record", str(out), "--cell", CELL,
                             "--connect", endpoint, *map(str, extra)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    read_line_starting(proc.stderr, "recording ")  # printed once the subscriber is declared
    return proc


def stop(proc, sig=signal.SIGINT):
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def publish_frames(session, n, period_s, *, start=0):
    """Publish n frames (and a seam result every 4th) at about period_s; return (key, bytes) sent."""
    import zenoh

    pubs = {k: session.declare_publisher(f"weldseam/{CELL}/{k}", congestion_control=zenoh.CongestionControl.BLOCK)
            for k in ("camera/frame", "seam/result")}
    wait_for(lambda: all(p.matching_status.matching for p in pubs.values()), what="the recorder's subscription")
    sent = []
    t0 = time.monotonic()
    for i in range(start, start + n):
        f = encode(depth_frame(i, stamp=time.time_ns()))
        pubs["camera/frame"].put(f)
        sent.append(("/camera/frame", f))
        if i % 4 == 0:
            s = encode(seam_message(i, time.time_ns()))
            pubs["seam/result"].put(s)
            sent.append(("/seam/result", s))
        time.sleep(max(0.0, t0 + (i - start + 1) * period_s - time.monotonic()))
    for p in pubs.values():
        p.undeclare()
    return sent


def graph_messages(path):
    with Recording(path) as rec:
        return [(m.topic, m.data, m.log_time) for m in rec.messages() if m.is_graph], rec.truncation


def count_graph_messages(path):
    """Graph messages readable so far in a file still being written (0 while it cannot be read)."""
    try:
        return len(graph_messages(path)[0])
    except Exception:
        return 0


def test_record_replay_record_gives_the_same_bytes_and_timing(hub, tmp_path):
    session, endpoint = hub
    first, second = tmp_path / "first.mcap", tmp_path / "second.mcap"
    rec = start_recorder(first, endpoint, "--flush-interval", "0.1")
    sent = publish_frames(session, 30, 1 / 30)
    wait_for(lambda: count_graph_messages(first) == len(sent), what="every sample on disk")
    rc, out, err = stop(rec)
    assert rc == 0, err
    assert "/camera/frame" in out
    got, cut = graph_messages(first)
    assert cut is None  # Ctrl-C finishes the file: summary and footer written
    assert [(t, d) for t, d, _ in got] == sent

    rec2 = start_recorder(second, endpoint, "--flush-interval", "0.1", "--topics", "camera/**", "--no-views")
    res = run_cli("replay", first, "--connect", endpoint, "--wait", "30", "--json", tmp_path / "replay.json")
    assert res.returncode == 0, res.stderr
    assert f"replayed {len(sent)} messages" in res.stdout
    camera = [(t, d) for t, d in sent if t == "/camera/frame"]
    wait_for(lambda: count_graph_messages(second) == len(camera), what="the replay on disk")
    rc, _, err = stop(rec2, signal.SIGTERM)  # SIGTERM finishes the file like Ctrl-C
    assert rc == 0, err
    again, cut = graph_messages(second)
    assert cut is None
    assert [(t, d) for t, d, _ in again] == camera  # bit for bit, stamps and seq included
    with Recording(second) as rec:  # --topics camera/** and --no-views: nothing else
        assert {m.topic for m in rec.messages()} == {"/camera/frame"}

    # timing: arrival times as both recorders saw them. Robust statistics only: on a loaded
    # 2-core machine any message can be descheduled for tens of ms (and the first ones over a
    # fresh Zenoh link are slow), which says nothing about the replay's clock.
    t1 = np.array([lt for t, _, lt in got if t == "/camera/frame"], dtype=np.int64)
    t2 = np.array([lt for _, _, lt in again], dtype=np.int64)
    offset = t2 - t1
    err_ms = np.abs(offset - np.median(offset)) / 1e6
    assert np.median(err_ms) < 5.0, err_ms  # the typical message keeps its recorded time within 5 ms
    i, j = np.triu_indices(len(t1), k=5)
    slope = np.median((t2[j] - t2[i]) / (t1[j] - t1[i]))  # Theil-Sen: the replay's rate, outliers ignored
    assert abs(slope - 1.0) < 0.02, slope


def test_a_recorder_killed_with_sigkill_leaves_a_replayable_file(hub, tmp_path):
    session, endpoint = hub
    out = tmp_path / "killed.mcap"
    rec = start_recorder(out, endpoint, "--flush-interval", "0.2")
    sent = publish_frames(session, 12, 0.01)

    wait_for(lambda: count_graph_messages(out) == len(sent), what="the recorder's time-based chunk flush")
    rec.kill()  # SIGKILL: no summary, no footer
    rec.wait(timeout=30)
    got, cut = graph_messages(out)
    assert [(t, d) for t, d, _ in got] == sent
    assert cut is not None and "no footer" in cut.reason

    import zenoh

    inbox: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(f"weldseam/{CELL}/**", lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes())))
    res = run_cli("replay", out, "--rate", "0", "--connect", endpoint, "--wait", "30")
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "stopped at byte" in warnings[0] and "no footer" in warnings[0]
    received = [inbox.get(timeout=30) for _ in sent]
    assert [d for _, d in received] == [d for _, d in sent]
    assert received[0][0] == f"weldseam/{CELL}/camera/frame"
    sub.undeclare()
    info = cli("info", out)
    assert info.returncode == 0 and "INCOMPLETE" in info.stdout


def test_replay_selects_topics_and_time_window(hub, tmp_path):
    """In-process Replayer: --topics, --start/--end, --rate 0 and --cell choose what goes out."""
    from weldseam.recording.writer import RecordingWriter

    session, _ = hub
    path = tmp_path / "w.mcap"
    t0 = 1_000_000_000
    with RecordingWriter(path, metadata={"cell": "recorded"}) as w:
        for i in range(20):  # 10 Hz for 2 s
            f = depth_frame(i, stamp=t0 + i * 100_000_000)
            w.write_graph_message("/camera/frame", f, channel_metadata={"weldseam.key": "camera/frame"})
            s = seam_message(i, f.stamp)
            w.write_graph_message("/seam/result", s, channel_metadata={"weldseam.key": "seam/result"})
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber("weldseam/**", lambda s: inbox.put((str(s.key_expr), s.payload.to_bytes())))
    opts = ReplayOptions(rate=0, start_s=0.5, end_s=1.0, topics=("camera/**",))
    rp = Replayer(session, path, cell="other", options=opts)
    try:
        assert rp.keys() == ["weldseam/other/camera/frame"]
        assert rp.wait_for_subscribers(30)
        stats = rp.run()
    finally:
        rp.close()
    expected = [encode(depth_frame(i, stamp=t0 + i * 100_000_000)) for i in range(5, 10)]
    got = [inbox.get(timeout=30) for _ in expected]
    assert [k for k, _ in got] == ["weldseam/other/camera/frame"] * 5
    assert [d for _, d in got] == expected
    assert stats.messages == 5 and stats.topics == {"/camera/frame": 5}
    time.sleep(0.2)
    assert inbox.empty()  # the seam channel and the Foxglove views were not published

    from weldseam.graph.message import decode

    rp = Replayer(session, path, options=ReplayOptions(rate=0, end_s=0.25, topics=("/camera/frame",), restamp=True))
    try:
        assert rp.cell == "recorded"  # from the recording's metadata
        before = time.time_ns()
        rp.run()
    finally:
        rp.close()
    restamped = [decode(inbox.get(timeout=30)[1]) for _ in range(3)]
    for i, m in enumerate(restamped):
        original = depth_frame(i, stamp=t0 + i * 100_000_000)
        assert m.stamp >= before and m.seq == original.seq and m.meta == original.meta
        np.testing.assert_array_equal(m.arrays["depth"], original.arrays["depth"])
    sub.undeclare()


def test_pacing_follows_the_recorded_offsets_scaled_by_rate():
    """Deterministic clock: each message is due at its offset / rate, lateness is measured."""
    from weldseam.recording.reader import RecordedMessage

    now = [0]

    def clock():
        return now[0]

    def sleep(s):
        now[0] += int(s * 1e9) + 1

    msgs = [RecordedMessage("/a", t, t, 0, b"", None, None) for t in (5_000, 105_000_000, 1_005_000_000)]
    out = [(m.log_time, now_at) for m, now_at in ((m, clock()) for m, _ in paced(iter(msgs), 2.0, clock=clock,
                                                                                   sleep=sleep))]
    due = [(t - 5_000) / 2 for t, _ in out]
    assert all(0 <= at - d < 2 for (_, at), d in zip(out, due))
    now[0] = 0
    assert [m.log_time for m, late in paced(iter(msgs), 0.0, clock=clock, sleep=sleep)] == [m.log_time for m in msgs]
    assert now[0] == 0  # rate 0 never sleeps


def test_ctrl_c_ends_a_recorder_started_with_sigint_ignored(hub, tmp_path):
    """A recorder launched from a non-interactive shell's background job inherits SIGINT ignored
    (POSIX shells do that to '&' jobs); Ctrl-C / SIGINT must still end it with a complete file."""
    session, endpoint = hub
    out = tmp_path / "background.mcap"
    # A shell that ignores SIGINT and execs the recorder, as a background job does (and no
    # preexec_fn: that forks this JAX-loaded test process instead of spawning).
    command = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "weldseam", "record", str(out),
                                                 "--cell", CELL, "--connect", endpoint])
    proc = subprocess.Popen(["sh", "-c", f"trap '' INT; exec {command}"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    read_line_starting(proc.stderr, "recording ")
    sent = publish_frames(session, 4, 0.01)
    code, stdout, err = stop(proc)
    assert code == 0, err
    got, cut = graph_messages(out)
    assert cut is None and [(t, d) for t, d, _ in got] == sent
