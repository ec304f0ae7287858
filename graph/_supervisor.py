"""The supervisor behind ``weldseam run``: start every process, restart crashes, stop cleanly.

- Each process group (by default one node) runs as a child ``python -m
  weldseam.graph._process``; with ``inproc`` all nodes run as threads here.
- A child that exits non-zero is restarted after an exponential backoff
  (0.5 s, 1 s, 2 s ... capped at 10 s; reset after 10 s of good running); each
  restart is logged and counted. A child that exits with :data:`EXIT_FATAL`
  (a :class:`FatalNodeError`, a bad parameter) is not restarted: the whole graph
  stops and :class:`GraphFatalError` carries its one line.
- Liveness: every node process publishes a heartbeat per node (``<prefix>/_hb/<node>``,
  every ``[graph] heartbeat_s``) and writes one byte per period into a pipe to the
  supervisor (not over Zenoh: a router restart must not look like a hang). A process
  that writes none for ``hang_periods``
  periods (SIGSTOPped, wedged, or its only node stuck in one call for
  ``_group.STALL_TIMEOUT_S``) is hung: it is
  killed (SIGKILL) and restarted like a crashed one. Every death or hang is reported on
  ``<prefix>/_health/<node>`` (``{"node", "alive": false, "reason"}``) as soon as it is
  seen, so nodes downstream (the robot) can stop without waiting for their own timeouts.
- SIGINT/SIGTERM (or ``duration``) stop the graph: children get SIGTERM, then
  SIGKILL after a grace period; children also die with the supervisor
  (PR_SET_PDEATHSIG), so nothing is left behind.
- In peer mode without endpoints the supervisor's own session is the local
  rendezvous: children connect to it on 127.0.0.1 and then to each other directly
  (gossip), so frames between processes take shared memory, not a detour.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, TextIO

from weldseam.errors import WeldseamError
from weldseam.graph._graphfile import GraphSpec, NodeSpec
from weldseam.graph._node import EXIT_FATAL
from weldseam.graph._stats import RunStats
from weldseam.graph._zenoh import undeclare_all

BACKOFF_INITIAL_S = 0.5
BACKOFF_MAX_S = 10.0
STABLE_AFTER_S = 10.0
STOP_GRACE_S = 5.0
BARRIER_TIMEOUT_S = 15.0
#: a process that has not sent its first heartbeat this long after its start is hung (SIGSTOPped
#: or wedged while importing); generous, as the first import of a pipeline can take a while
START_TIMEOUT_S = 60.0


class GraphFatalError(WeldseamError):
    """A node failed in a way a restart cannot fix; the graph was stopped."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class _Unit:
    """A process group (child process) or, with ``inproc``, one node thread."""

    name: str
    specs: list[NodeSpec]
    restart: bool
    proc: subprocess.Popen | None = None
    thread: object | None = None
    started: float = 0.0
    next_start: float | None = 0.0
    failures: int = 0
    finished: bool = False
    fatal_file: str = ""
    hung: bool = False
    beat_fd: int | None = None        # read end of the child's heartbeat pipe
    last_beat: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def node_names(self) -> list[str]:
        return [s.name for s in self.specs]


class Supervisor:
    def __init__(self, graph: GraphSpec, *, host: str | None = None, inproc: bool = False,
                 duration_s: float | None = None, out: TextIO | None = None,
                 log: Callable[[str], None] | None = None, quiet: bool = False, timeline_s: float | None = 10.0):
        """``timeline_s``: period of the summary's timeline (resident memory, latency) and drift."""
        from weldseam.graph._timeline import Timeline

        self.graph = graph
        self.timeline = Timeline(timeline_s, duration_s, end_to_end=bool(graph.report.get("end_to_end"))) \
            if timeline_s else None
        self.host = host
        self.inproc = inproc
        self.duration_s = duration_s
        self.out = out or sys.stdout
        self.quiet = quiet
        self._log = log or (lambda text: (sys.stderr.write(f"{time.strftime('%H:%M:%S')} [supervisor] {text}\n"),
                                          sys.stderr.flush()))
        self.stop_event = threading.Event()
        specs = graph.nodes_on(host)
        if not specs:
            raise WeldseamError(f"{graph.path}: no nodes run on host {host!r}")
        self.stats = RunStats([s.name for s in specs], graph.report)
        self.fatal: str | None = None
        self._tmpdir = tempfile.mkdtemp(prefix="weldseam-run-")
        self._bus = None
        self._stats_sub = None
        self._child_connect: list[str] = []
        self._child_listen: list[str] = []
        self._ready_lock = threading.Lock()
        self._ready_pending: set[str] = set()
        self._ready_seen: set[str] = set()
        self._barrier_open = False

    def log(self, text: str) -> None:
        self._log(text)

    @property
    def session(self):
        """The supervisor's own Zenoh session while running (None before and after)."""
        return getattr(self._bus, "session", None) if self._bus is not None else None

    # -- public ------------------------------------------------------------------------
    def request_stop(self, *_args) -> None:
        self.stop_event.set()

    def run(self) -> dict:
        """Run until ``duration_s``, a stop request or a fatal error; return the summary."""
        t0 = time.monotonic()
        try:
            self._open_session()
            units = self._units()
            if self.inproc:
                if any(o.qos == "latest" for u in units for s in u.specs for o in s.outputs.values()):
                    self._bus.provider()  # create and pre-fault the SHM pool before the first frame
                now = time.monotonic()
                for unit in units:
                    self._tend(unit, now)
                self._launch_all(units)
            last_print = time.monotonic()
            while not self.stop_event.is_set():
                now = time.monotonic()
                if self.duration_s is not None and now - t0 >= self.duration_s:
                    break
                for unit in units:
                    self._tend(unit, now)
                    if self.fatal:
                        break
                self._tend_barrier(units, now, t0)
                if self.fatal:
                    break
                if self.timeline is not None and self.timeline.due(now - t0):
                    self._sample(units, now - t0)
                if all(u.finished for u in units):
                    self.log("every node finished")
                    break
                if not self.quiet and now - last_print >= self.graph.stats_period_s:
                    last_print = now
                    self.out.write(self.stats.table(self.graph.stats_period_s) + "\n\n")
                    self.out.flush()
                self.stop_event.wait(0.05)
            self._stop_all(units)
        finally:
            self._close_session()
        duration = time.monotonic() - t0
        summary = self.stats.summary(round(duration, 3))
        if self.timeline is not None:
            from weldseam.graph._timeline import lost_reliable

            summary["lost_reliable"] = lost_reliable(summary["nodes"], self.graph)
            summary["timeline_period_s"] = self.timeline.period_s
            summary["drift"] = self.timeline.drift(duration)
            summary["timeline"] = self.timeline.points
        if self.fatal:
            summary["fatal"] = self.fatal
        return summary

    def _sample(self, units: list[_Unit], t_s: float) -> None:
        from weldseam.graph._timeline import rss_mb

        rss = {"supervisor": rss_mb(os.getpid())}
        for u in units:
            if u.proc is not None and u.proc.poll() is None:
                rss[u.name] = rss_mb(u.proc.pid)
        self.timeline.sample(t_s, rss, self.stats.take_window())

    # -- sessions ----------------------------------------------------------------------
    def _open_session(self) -> None:
        from weldseam.graph._zenoh import ZenohBus

        settings = self.graph.zenoh_for(self.host)
        listen = None
        if settings.mode == "peer" and not settings.connect and not settings.listen:
            port = free_port()
            listen = [f"tcp/127.0.0.1:{port}"]
            self._child_connect = listen
            self._child_listen = ["tcp/127.0.0.1:0"]
        elif settings.mode == "router":
            port = free_port()
            listen = list(settings.listen) + [f"tcp/127.0.0.1:{port}"]
            self._child_connect = [f"tcp/127.0.0.1:{port}"]
        self._bus = ZenohBus.open(settings, listen=listen)
        if not self.inproc:
            def on_stats(sample) -> None:
                try:
                    self.stats.ingest(json.loads(sample.payload.to_bytes()))
                except (ValueError, TypeError):
                    pass

            self._stats_sub = self._bus.session.declare_subscriber(f"{self.graph.stats_key}/*", on_stats)

            def on_ready(sample) -> None:
                with self._ready_lock:
                    self._ready_pending.add(str(sample.key_expr).rsplit("/", 1)[-1])

            self._ready_sub = self._bus.session.declare_subscriber(self._ctl("ready", "*"), on_ready)

    def _ctl(self, what: str, process: str) -> str:
        return f"{self.graph.prefix}/_ctl/{what}/{self.host or '-'}/{process}"

    def _tend_barrier(self, units: list[_Unit], now: float, t0: float) -> None:
        """Open the start barrier once every process is ready (or after a timeout); answer readies."""
        if self.inproc:
            return
        with self._ready_lock:
            pending, self._ready_pending = self._ready_pending, set()
        self._ready_seen |= pending
        if not self._barrier_open:
            waiting = [u.name for u in units if not u.finished and u.name not in self._ready_seen]
            if not waiting or now - t0 > BARRIER_TIMEOUT_S:
                if waiting:
                    self.log(f"start barrier: still waiting for {', '.join(waiting)}; starting anyway")
                self._barrier_open = True
                pending = set(self._ready_seen)
        if self._barrier_open:
            for name in pending:
                self._bus.session.put(self._ctl("go", name), b"")

    def _close_session(self) -> None:
        undeclare_all(sub for sub in (self._stats_sub, getattr(self, "_ready_sub", None)) if sub is not None)
        if self._bus is not None:
            self._bus.close()

    # -- units -------------------------------------------------------------------------
    def _units(self) -> list[_Unit]:
        if self.inproc:
            from weldseam.graph._group import NodeGroup

            self._group = NodeGroup(self.graph, self._bus, lambda name, snap: self.stats.ingest(snap))
            return [_Unit(s.name, [s], s.restart) for s in self.graph.nodes_on(self.host)]
        return [_Unit(name, specs, all(s.restart for s in specs))
                for name, specs in self.graph.processes(self.host).items()]

    def _tend(self, unit: _Unit, now: float) -> None:
        if unit.finished:
            return
        if unit.next_start is not None:
            if now >= unit.next_start:
                self._start(unit)
            return
        rc = self._exit_code(unit)
        if rc is None:
            if unit.failures and now - unit.started > STABLE_AFTER_S:
                unit.failures = 0
            self._check_hung(unit, now)
            return
        names = ", ".join(unit.node_names)
        what = "node" if self.inproc else "process"
        if rc != 0:
            how = "hung" if unit.hung else (f"signal {-rc}" if rc < 0 else f"exit status {rc}")
            self._report_down(unit, f"process {unit.name!r} {'hung' if unit.hung else 'died'} ({how})")
        if rc == 0:
            self.log(f"{what} {unit.name!r} ({names}) finished")
            unit.finished = True
            return
        if rc == EXIT_FATAL:
            reason = self._fatal_reason(unit) or f"{what} {unit.name!r} failed with a configuration error"
            self.fatal = reason
            self.log(f"fatal: {reason} (not restarting; stopping the graph)")
            unit.finished = True
            return
        how = "hung: no heartbeat, killed" if unit.hung else (f"signal {-rc}" if rc < 0 else f"exit status {rc}")
        unit.hung = False
        if not unit.restart:
            self.log(f"{what} {unit.name!r} ({names}) died ({how}); restart = false, leaving it down")
            unit.finished = True
            return
        delay = min(BACKOFF_MAX_S, BACKOFF_INITIAL_S * (2 ** unit.failures))
        unit.failures += 1
        unit.next_start = now + delay
        self.stats.restarted(unit.node_names)
        self.log(f"{what} {unit.name!r} ({names}) died ({how}); restarting in {delay:.1f} s "
                 f"(restart #{self.stats.nodes[unit.node_names[0]].restarts})")

    def _check_hung(self, unit: _Unit, now: float) -> None:
        """SIGKILL a process whose nodes all stopped beating; _tend then restarts it like a crash."""
        if self.inproc or unit.hung or unit.proc is None or unit.beat_fd is None:
            return
        try:
            while os.read(unit.beat_fd, 4096):
                unit.last_beat = now
        except BlockingIOError:
            pass
        except OSError:
            return
        if unit.last_beat <= unit.started:
            if now - unit.started <= START_TIMEOUT_S:
                return                  # not beating yet (starting up): a crash is still noticed
            unit.last_beat = unit.started   # never beat (hung while starting): hung like any other
        silent = now - unit.last_beat
        if silent > self.graph.heartbeat_s * self.graph.hang_periods:
            unit.hung = True
            self.log(f"process {unit.name!r} ({', '.join(unit.node_names)}) hung: no heartbeat for "
                     f"{silent:.2f} s; killing it")
            self._report_down(unit, f"process {unit.name!r} hung (no heartbeat for {silent:.2f} s)")
            try:
                unit.proc.kill()
            except ProcessLookupError:
                pass

    @staticmethod
    def _close_beat_pipe(unit: _Unit) -> None:
        if unit.beat_fd is not None:
            try:
                os.close(unit.beat_fd)
            except OSError:
                pass
            unit.beat_fd = None

    def _report_down(self, unit: _Unit, reason: str) -> None:
        if self.inproc or self._bus is None or unit.extra.get("reported_down") == unit.started:
            return
        unit.extra["reported_down"] = unit.started
        import zenoh

        for name in unit.node_names:
            try:
                self._bus.session.put(f"{self.graph.health_key}/{name}",
                                      json.dumps({"node": name, "alive": False, "reason": reason}).encode(),
                                      congestion_control=zenoh.CongestionControl.BLOCK,
                                      priority=zenoh.Priority.INTERACTIVE_HIGH)
            except Exception as exc:  # the report is an early warning; the robot's timeouts still hold
                self.log(f"could not report {name!r} down: {exc}")

    def _start(self, unit: _Unit) -> None:
        unit.next_start = None
        unit.started = time.monotonic()
        if self.inproc:
            self._start_thread(unit)
            return
        unit.fatal_file = os.path.join(self._tmpdir, f"{unit.name}.fatal")
        if os.path.exists(unit.fatal_file):
            os.unlink(unit.fatal_file)
        cmd = [sys.executable, "-m", "weldseam.graph._process", self.graph.path, unit.name]
        if self.host:
            cmd += ["--host", self.host]
        for ep in self._child_connect:
            cmd += ["--connect", ep]
        for ep in self._child_listen:
            cmd += ["--listen", ep]
        self._close_beat_pipe(unit)
        beat_r, beat_w = os.pipe()
        os.set_blocking(beat_r, False)
        os.set_blocking(beat_w, False)
        unit.beat_fd, unit.last_beat = beat_r, 0.0
        env = dict(os.environ, WELDSEAM_FATAL_FILE=unit.fatal_file, WELDSEAM_SUPERVISOR_PID=str(os.getpid()),
                   WELDSEAM_HEARTBEAT_FD=str(beat_w))
        try:
            unit.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, pass_fds=(beat_w,))
        finally:
            os.close(beat_w)
        self.log(f"started process {unit.name!r} (pid {unit.proc.pid}): {', '.join(unit.node_names)}")

    def _start_thread(self, unit: _Unit) -> None:
        from weldseam.graph._group import NodeStartError

        spec = unit.specs[0]
        try:
            unit.thread = self._group.prepare_node(spec)
            unit.extra.pop("start_error", None)
        except NodeStartError as exc:
            unit.thread = None
            unit.extra["start_error"] = exc
            return
        if unit.extra.get("launched_once"):
            self._group.launch(unit.thread)
        self.log(f"started node {spec.name!r} (thread)")

    def _launch_all(self, units: list[_Unit]) -> None:
        """In-process start barrier: every node's subscriptions exist before any node runs."""
        for unit in units:
            if unit.thread is not None and not unit.extra.get("launched_once"):
                unit.extra["launched_once"] = True
                self._group.launch(unit.thread)

    def _exit_code(self, unit: _Unit) -> int | None:
        if not self.inproc:
            return None if unit.proc is None else unit.proc.poll()
        err = unit.extra.get("start_error")
        if err is not None:
            unit.extra["reason"] = f"node {err.name!r}: {err}"
            if not err.fatal:
                sys.stderr.write(err.traceback)
            return EXIT_FATAL if err.fatal else 1
        t = unit.thread
        if t is None or t.is_alive():
            return None
        if t.error is None:
            return 0
        if t.fatal:
            unit.extra["reason"] = f"node {t.io.name!r}: {t.describe_error()}"
            return EXIT_FATAL
        sys.stderr.write(f"node {t.io.name!r} crashed:\n{t.traceback}")
        return 1

    def _fatal_reason(self, unit: _Unit) -> str | None:
        if self.inproc:
            return unit.extra.get("reason")
        try:
            with open(unit.fatal_file, encoding="utf-8") as f:
                return f.read().strip() or None
        except OSError:
            return None

    def _stop_all(self, units: list[_Unit]) -> None:
        if self.inproc:
            if hasattr(self, "_group") and not self._group.stop(STOP_GRACE_S):
                self.log("a node did not stop within the grace period")
            return
        live = [u for u in units if u.proc is not None and u.proc.poll() is None]
        for u in live:
            try:
                u.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE_S
        for u in live:
            try:
                u.proc.wait(max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.log(f"process {u.name!r} ignored SIGTERM for {STOP_GRACE_S:g} s: SIGKILL")
                u.proc.kill()
                u.proc.wait()
        for u in units:
            self._close_beat_pipe(u)
        # Let the final stats reports (sent as each child stops) arrive.
        time.sleep(0.2)
