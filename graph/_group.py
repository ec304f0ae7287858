"""Nodes that share one process (and one Zenoh session); their stats go to the supervisor."""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import traceback
from typing import Callable

from weldseam.graph._graphfile import GraphSpec, NodeSpec
from weldseam.graph._node import FatalNodeError, NodeIO
from weldseam.graph._thread import NodeThread
from weldseam.graph._zenoh import undeclare_all

StatsSink = Callable[[str, dict], None]

#: a node thread that has not called into its io (recv, send, wait) for this long stops its
#: heartbeat, so the supervisor treats it as hung; generous, as a first frame may compile kernels
STALL_TIMEOUT_S = 60.0


class NodeStartError(Exception):
    """A node's constructor failed; ``fatal`` says whether a restart could help."""

    def __init__(self, name: str, text: str, fatal: bool, tb: str = ""):
        super().__init__(text)
        self.name, self.fatal, self.traceback = name, fatal, tb


def make_logger(name: str) -> Callable[[str], None]:
    lock = threading.Lock()

    def log(text: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        with lock:
            sys.stderr.write(f"{stamp} [{name}] {text}\n")
            sys.stderr.flush()

    return log


class NodeGroup:
    """Start, watch and stop a set of nodes over one bus; report their stats periodically."""

    def __init__(self, graph: GraphSpec, bus, stats_sink: StatsSink | None = None, *,
                 stats_period_s: float = 1.0, instance: str | None = None, heartbeats: bool = False,
                 heartbeat_fd: int | None = None):
        """``heartbeats``: publish each node's heartbeat on ``<prefix>/_hb/<node>`` every
        ``graph.heartbeat_s`` and follow the supervisor's health reports of upstream nodes
        (a node process does; in-process runs have no one to restart a hung thread).
        ``heartbeat_fd``: a pipe to the supervisor that gets one byte per period while the
        nodes make progress; it, not Zenoh, tells the supervisor this process is alive, so
        a lost link (a router restart) is never mistaken for a hung process."""
        self.graph = graph
        self.bus = bus
        self.stats_sink = stats_sink
        self.stats_period_s = stats_period_s
        self.instance = instance or f"{os.getpid()}-{time.monotonic_ns()}"
        self.threads: dict[str, NodeThread] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._stats_thread = threading.Thread(target=self._stats_loop, name="stats", daemon=True)
        self._instances: dict[str, str] = {}
        self.heartbeats = heartbeats and hasattr(bus, "session")
        self.heartbeat_fd = heartbeat_fd
        self._heartbeat_thread = threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        self._heartbeat_pubs: dict[str, object] = {}
        self._down: dict[str, str] = {}          # upstream node reported down -> why
        self._last_beat: dict[str, float] = {}   # upstream node -> monotonic s of its last heartbeat here
        self._watched: set[str] = set()
        self._health_subs: list = []

    def prepare_node(self, spec: NodeSpec, on_exit: Callable[[NodeThread], None] | None = None) -> NodeThread:
        """Construct the node and its NodeIO (subscriptions declared); the thread is not started."""
        try:
            node = spec.cls(**spec.params)
        except BaseException as exc:
            from weldseam.errors import InputError

            fatal = isinstance(exc, (FatalNodeError, InputError, TypeError))
            text = str(exc) or type(exc).__name__
            raise NodeStartError(spec.name, text if fatal else f"{type(exc).__name__}: {text}", fatal,
                                 traceback.format_exc()) from None
        io = NodeIO(spec.name, node, self.bus, spec.inputs, spec.outputs, spec.params, log=make_logger(spec.name))
        if self.heartbeats:
            upstream = self.graph.upstream(spec.name)
            self._watch_health(upstream)
            io._upstream_down = lambda: self._upstream_down(upstream)
        thread = NodeThread(node, io, on_exit=on_exit)
        with self._lock:
            old = self.threads.get(spec.name)
            self.threads[spec.name] = thread
            self._instances[spec.name] = f"{self.instance}-{time.monotonic_ns()}"
        if old is not None:
            old.io.close()
        return thread

    def launch(self, thread: NodeThread) -> None:
        thread.start()
        if not self._stats_thread.is_alive() and self.stats_sink is not None and not self._stop.is_set():
            try:
                self._stats_thread.start()
            except RuntimeError:
                pass
        if self.heartbeats and not self._heartbeat_thread.is_alive() and not self._stop.is_set():
            try:
                self._heartbeat_thread.start()
            except RuntimeError:
                pass

    # -- liveness ------------------------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        import zenoh

        period = self.graph.heartbeat_s
        while not self._stop.wait(period):
            with self._lock:
                items = [(name, t, self._instances[name]) for name, t in self.threads.items()]
            now = time.monotonic()
            beating = False
            for name, thread, instance in items:
                if not thread.is_alive() or now - thread.io.last_progress > STALL_TIMEOUT_S:
                    continue
                beating = True
                pub = self._heartbeat_pubs.get(name)
                if pub is None:
                    pub = self._heartbeat_pubs[name] = self.bus.session.declare_publisher(
                        f"{self.graph.heartbeat_key}/{name}", congestion_control=zenoh.CongestionControl.DROP,
                        priority=zenoh.Priority.INTERACTIVE_HIGH, express=True)
                try:
                    pub.put(json.dumps({"node": name, "instance": instance, "pid": os.getpid()}).encode())
                except Exception:
                    pass
            if beating and self.heartbeat_fd is not None:
                try:
                    os.write(self.heartbeat_fd, b".")
                except BlockingIOError:
                    pass                    # the supervisor has not read for a while: it still sees beats
                except OSError:
                    self.heartbeat_fd = None   # the supervisor is gone; PDEATHSIG ends us

    def _upstream_down(self, upstream: set[str]) -> dict[str, str]:
        """Upstream nodes reported down by the supervisor, or whose heartbeat went quiet.

        A quiet heartbeat is the fast signal: a SIGSTOPped or wedged process, or one cut
        off, is seen after ``stale_periods`` x ``heartbeat_s`` here, where the supervisor
        waits ``hang_periods`` before it kills the process. Only a node heard from at least
        once counts (one still starting up is not down), and the report clears with its
        next heartbeat.
        """
        down = {n: why for n, why in list(self._down.items()) if n in upstream}
        limit = self.graph.heartbeat_s * self.graph.stale_periods
        now = time.monotonic()
        for n, beat in list(self._last_beat.items()):
            if n in upstream and n not in down and now - beat > limit:
                down[n] = f"no heartbeat for {now - beat:.3f} s (limit {limit:.3f} s)"
        return down

    def _watch_health(self, nodes: set[str]) -> None:
        """Follow the supervisor's reports on ``nodes``: down on a report, up on their next heartbeat."""
        new = set(nodes) - self._watched
        if not new:
            return
        self._watched |= new
        session = self.bus.session

        def on_health(sample) -> None:
            try:
                report = json.loads(sample.payload.to_bytes())
                name = str(report["node"])
            except (ValueError, KeyError, TypeError):
                return
            if name in new and report.get("alive") is False:
                self._down[name] = str(report.get("reason", "reported dead"))

        def on_heartbeat(sample) -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            self._last_beat[name] = time.monotonic()
            self._down.pop(name, None)

        subs = [session.declare_subscriber(f"{self.graph.health_key}/{n}", on_health) for n in new]
        subs += [session.declare_subscriber(f"{self.graph.heartbeat_key}/{n}", on_heartbeat) for n in new]
        self._health_subs.extend(subs)

    def start_node(self, spec: NodeSpec, on_exit: Callable[[NodeThread], None] | None = None) -> NodeThread:
        thread = self.prepare_node(spec, on_exit)
        self.launch(thread)
        return thread

    def _stats_loop(self) -> None:
        while not self._stop.wait(self.stats_period_s):
            self.publish_stats()

    def publish_stats(self) -> None:
        if self.stats_sink is None:
            return
        with self._lock:
            items = [(name, t, self._instances[name]) for name, t in self.threads.items()]
        for name, thread, instance in items:
            snap = thread.io.stats(drain=True)
            snap["instance"] = instance
            snap["pid"] = os.getpid()
            snap["alive"] = thread.is_alive()
            try:
                self.stats_sink(name, snap)
            except Exception:
                pass

    def stop(self, grace_s: float = 3.0) -> bool:
        """Ask every node to stop, wait up to ``grace_s``; True when all stopped in time."""
        self._stop.set()
        with self._lock:
            threads = list(self.threads.values())
        for t in threads:
            t.io.request_stop()
        deadline = time.monotonic() + grace_s
        for t in threads:
            if t.ident is not None:
                t.join(max(0.0, deadline - time.monotonic()))
        self.publish_stats()
        for t in threads:
            t.io.close()
        undeclare_all([*self._health_subs, *self._heartbeat_pubs.values()])
        return not any(t.is_alive() for t in threads)


def zenoh_stats_sink(bus, graph: GraphSpec) -> StatsSink:
    """Stats as JSON on ``<prefix>/_stats/<node>`` (reliable), one publisher per node."""
    import zenoh

    pubs: dict[str, object] = {}

    def sink(name: str, snap: dict) -> None:
        pub = pubs.get(name)
        if pub is None:
            pub = pubs[name] = bus.session.declare_publisher(
                f"{graph.stats_key}/{name}", congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.BACKGROUND)
        pub.put(json.dumps(snap, separators=(",", ":")).encode())

    return sink
