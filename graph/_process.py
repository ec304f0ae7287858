"""Entry point of one node process: ``python -m weldseam.graph._process GRAPH PROCESS [--host H]``.

Started by the supervisor. Exit status: 0 stopped or finished, 1 crashed (the
supervisor restarts it), :data:`EXIT_FATAL` (78) a configuration error that a
restart cannot fix; its one-line reason is written to ``$WELDSEAM_FATAL_FILE``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from dataclasses import replace


def _die_with_parent() -> None:
    """Linux: get SIGTERM when the supervisor dies, even by SIGKILL (no orphans)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        return
    parent = os.environ.get("WELDSEAM_SUPERVISOR_PID")
    if parent and os.getppid() != int(parent):
        os._exit(1)  # the supervisor died before prctl took effect


def _fatal(text: str) -> None:
    from weldseam.graph._node import EXIT_FATAL

    path = os.environ.get("WELDSEAM_FATAL_FILE")
    if path:
        try:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError:
            path = None
    if not path:  # the supervisor prints it otherwise
        sys.stderr.write(f"error: {text}\n")
    sys.stderr.flush()
    os._exit(EXIT_FATAL)


BARRIER_TIMEOUT_S = 20.0
HARD_EXIT_S = 8.0


def ctl_key(graph, what: str, host: str | None, process: str) -> str:
    return f"{graph.prefix}/_ctl/{what}/{host or '-'}/{process}"


def wait_for_go(bus, graph, host: str | None, process: str, stop: threading.Event) -> bool:
    """Start barrier: every process of the host declares its subscriptions before any node runs.

    We announce ``_ctl/ready`` (again every 0.25 s) until the supervisor answers ``_ctl/go``,
    which it does once all its processes are ready, so no first message is lost to a
    subscriber that did not exist yet. Gives up (and starts) after BARRIER_TIMEOUT_S.
    """
    go = threading.Event()
    sub = bus.session.declare_subscriber(ctl_key(graph, "go", host, process), lambda s: go.set())
    try:
        deadline = time.monotonic() + BARRIER_TIMEOUT_S
        while not go.is_set() and not stop.is_set() and time.monotonic() < deadline:
            bus.session.put(ctl_key(graph, "ready", host, process), b"")
            go.wait(0.25)
    finally:
        sub.undeclare()
    return go.is_set()


def main(argv: list[str] | None = None) -> int:
    _die_with_parent()
    ap = argparse.ArgumentParser(prog="weldseam-node")
    ap.add_argument("graph")
    ap.add_argument("process")
    ap.add_argument("--host")
    ap.add_argument("--connect", action="append", default=[], help="extra endpoint (the supervisor's)")
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--no-barrier", action="store_true", help="start at once (no start barrier)")
    args = ap.parse_args(argv)

    stop = threading.Event()

    def on_signal(*_args) -> None:
        if not stop.is_set():
            stop.set()
            # Whatever hangs on the way out (a device call, a session close to a dead peer),
            # this process is gone HARD_EXIT_S after being asked to stop.
            threading.Timer(HARD_EXIT_S, os._exit, (1,)).start()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    from weldseam.errors import InputError
    from weldseam.graph._graphfile import load_graph
    from weldseam.graph._group import NodeGroup, NodeStartError, zenoh_stats_sink
    from weldseam.graph._zenoh import ZenohBus

    try:
        graph = load_graph(args.graph)
        specs = graph.processes(args.host).get(args.process)
        if not specs:
            _fatal(f"{args.graph}: no process {args.process!r} on host {args.host!r}")
        settings = graph.zenoh_for(args.host)
        if settings.mode == "router":  # the supervisor is this host's router; its nodes are its clients
            settings = replace(settings, mode="client", listen=())
        if args.connect:
            settings = replace(settings, connect=tuple(settings.connect) + tuple(args.connect))
        bus = ZenohBus.open(settings, listen=args.listen or None)
    except InputError as exc:
        _fatal(str(exc))
        return 2
    exited = threading.Event()
    fd = os.environ.get("WELDSEAM_HEARTBEAT_FD")
    group = NodeGroup(graph, bus, zenoh_stats_sink(bus, graph), heartbeats=True,
                      heartbeat_fd=int(fd) if fd and fd.isdigit() else None)
    rc = 0
    try:
        threads = []
        for spec in specs:
            try:
                threads.append(group.prepare_node(spec, on_exit=lambda t: exited.set()))
            except NodeStartError as exc:
                if exc.fatal:
                    group.stop(1.0)
                    _fatal(f"node {exc.name!r}: {exc}")
                sys.stderr.write(exc.traceback)
                raise SystemExit(1)
        if any(o.qos == "latest" for spec in specs for o in spec.outputs.values()):
            bus.provider()  # create and pre-fault the SHM pool now, not on the first frame
        if not args.no_barrier:
            wait_for_go(bus, graph, args.host, args.process, stop)
        for t in threads:
            group.launch(t)
        while not stop.is_set():
            if exited.wait(0.2):
                exited.clear()
                threads = list(group.threads.values())
                for t in threads:
                    if not t.is_alive() and t.error is not None:
                        if t.fatal:
                            group.stop(1.0)
                            _fatal(f"node {t.io.name!r}: {t.describe_error()}")
                        sys.stderr.write(f"node {t.io.name!r} crashed:\n{t.traceback}")
                        rc = 1
                        stop.set()
                if all(not t.is_alive() for t in threads):
                    break  # every node finished
        clean = group.stop(3.0)
    finally:
        try:
            bus.close()
        except Exception:
            pass
    sys.stderr.flush()
    os._exit(rc if clean else (rc or 1))  # a node stuck in a device call must not keep us alive


if __name__ == "__main__":
    sys.exit(main())
