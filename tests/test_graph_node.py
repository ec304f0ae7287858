"""The node API in-process (no sockets): ports, QoS, seq/stamp, watchdog, malformed input."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from weldseam.graph import FatalNodeError, LocalBus, Message, Node, NodeIO
from weldseam.graph._node import InputSpec, OutputSpec
from weldseam.graph.message import encode
from weldseam.graph.testing import NodeHarness


class Scale(Node):
    inputs = {"frame": "latest"}
    outputs = {"frame": "latest"}

    def __init__(self, factor: float = 2.0):
        self.factor = factor

    def on_input(self, port, msg, io):
        io.send("frame", Message("weldseam/depth", stamp=msg.stamp,
                                 arrays={"depth": msg.arrays["depth"] * self.factor}))


def test_outputs_keep_the_input_stamp_and_number_their_own_seq():
    with NodeHarness(Scale, params={"factor": 3.0}) as h:
        for i in range(3):
            h.send("frame", Message("weldseam/depth", stamp=1000 + i, arrays={"depth": np.full((2, 2), i, np.float32)}))
            out = h.recv("frame")
            assert out.stamp == 1000 + i
            assert out.seq == i
            np.testing.assert_array_equal(out.arrays["depth"], np.full((2, 2), 3.0 * i, np.float32))


def test_malformed_messages_are_logged_and_dropped_and_the_node_keeps_working():
    class Count(Node):
        inputs = {"in": "reliable"}
        outputs = {"n": "reliable"}

        def on_input(self, port, msg, io):
            io.send("n", Message("n", meta={"v": msg.meta["v"]}))

    good = encode(Message("n", meta={"v": 1}))
    with NodeHarness(Count) as h:
        h.send_raw("in", b"WSM1\xff\xff\xff\x7fjunk")          # header longer than the message
        h.send_raw("in", good[: len(good) // 2] + b"")         # truncated
        h.send_raw("in", encode(Message("x", arrays={"a": np.zeros(100)}))[:-8])  # truncated buffer
        h.send("in", Message("n", meta={"v": 7}))
        assert h.recv("n").meta["v"] == 7
        stats = h.io.stats()
    assert stats["inputs"]["in"]["malformed"] == 3
    assert any("malformed" in line for line in h.logs)


def test_latest_input_hands_a_slow_consumer_the_newest_message_only():
    bus = LocalBus()
    io = NodeIO("slow", None, bus, {"in": InputSpec("k/in", "latest")}, {})
    pub = bus.publisher("k/in", "latest", "src")
    for i in range(50):
        pub.put(Message("f", seq=i, stamp=i + 1))
    port, msg = io.recv(timeout=1.0)
    assert port == "in" and msg.stamp == 50
    assert io.recv(timeout=0.05) is None
    st = io.stats()["inputs"]["in"]
    assert st["overwritten"] == 49 and st["gaps"] == 0


def test_reliable_input_keeps_every_message_in_order_and_counts_gaps():
    bus = LocalBus()
    io = NodeIO("n", None, bus, {"in": InputSpec("k/in", "reliable")}, {})
    for seq in [0, 1, 2, 5, 6]:
        bus.put_raw("k/in", encode(Message("c", seq=seq, stamp=1)), source="src")
    got = [io.recv(timeout=1.0)[1].seq for _ in range(5)]
    assert got == [0, 1, 2, 5, 6]
    assert io.stats()["inputs"]["in"]["gaps"] == 2


def test_watchdog_reports_stale_then_fresh():
    events = []

    class Gate(Node):
        inputs = {"in": "latest"}
        watchdog = {"in": 0.15}

        def on_stale(self, port, io):
            events.append(("stale", port))

        def on_fresh(self, port, io):
            events.append(("fresh", port))

    with NodeHarness(Gate) as h:
        h.send("in", Message("p"))
        deadline = time.monotonic() + 5
        while ("stale", "in") not in events and time.monotonic() < deadline:
            time.sleep(0.02)
        assert h.io.stale("in")
        h.send("in", Message("p"))
        while events.count(("fresh", "in")) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert events[:3] == [("fresh", "in"), ("stale", "in"), ("fresh", "in")]


def test_a_node_with_its_own_loop_gets_its_messages_and_watchdog_events_on_that_loop():
    """One model: ``run`` is the loop; ``on_stale``/``on_fresh`` run inside its ``recv``,
    on the loop's thread, so the node's state needs no lock."""
    events = []

    class Ticker(Node):
        inputs = {"in": "latest"}
        watchdog = {"in": 0.1}

        def run(self, io):
            self.loop = threading.get_ident()
            while not io.stopping:
                got = io.recv(timeout=0.02)
                if got is not None:
                    events.append(("message", threading.get_ident()))

        def on_stale(self, port, io):
            events.append(("stale", threading.get_ident()))

        def on_fresh(self, port, io):
            events.append(("fresh", threading.get_ident()))

    with NodeHarness(Ticker) as h:
        h.send("in", Message("p"))
        deadline = time.monotonic() + 5
        while [e for e, _ in events].count("stale") < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        h.send("in", Message("p"))
        while [e for e, _ in events].count("message") < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
    kinds = [e for e, _ in events]
    assert kinds[:5] == ["fresh", "message", "stale", "fresh", "message"]
    assert {thread for _, thread in events} == {h.node.loop}


def test_iteration_ends_when_the_node_is_asked_to_stop():
    bus = LocalBus()
    io = NodeIO("n", None, bus, {"in": InputSpec("k/in", "reliable")}, {"out": OutputSpec("k/out")})
    seen = []
    t = threading.Thread(target=lambda: seen.extend(p for p, _ in io))
    t.start()
    bus.put_raw("k/in", encode(Message("c")), source="s")
    time.sleep(0.05)
    io.request_stop()
    t.join(2.0)
    assert not t.is_alive() and seen == ["in"]
    assert io.stopping


def test_fatal_error_at_start_surfaces_as_such():
    class NoCamera(Node):
        outputs = {"frame": "latest"}

        def start(self, io):
            raise FatalNodeError("no OAK camera attached")

    h = NodeHarness(NoCamera).start()
    h.thread.join(2.0)
    assert h.thread.fatal and "no OAK camera" in h.thread.describe_error()
    with pytest.raises(FatalNodeError):
        h.stop()


def test_send_on_an_unknown_port_names_the_ports():
    bus = LocalBus()
    io = NodeIO("n", None, bus, {}, {"out": OutputSpec("k/out")})
    with pytest.raises(KeyError, match="outputs"):
        io.send("nope", Message("x"))
