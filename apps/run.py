"""``weldseam run`` and ``weldseam router`` (``weldseam bench graph`` lives in graph/bench.py)."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

# the cells ship inside the graph package; find_spec locates it without importing it (--help)
DEFAULT_GRAPH = Path(importlib.util.find_spec("weldseam.graph").submodule_search_locations[0]).resolve() / "cells" / "default.toml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a dataflow graph (the bundled default cell without GRAPH)",
                       description="Start every node of a graph file as its own process, supervise them "
                                   "(restart crashes with backoff, stop cleanly on Ctrl-C/SIGTERM), print each "
                                   "node's rate, latency and drops every few seconds and a summary at the end.")
    p.add_argument("graph", nargs="?", help=f"graph file (TOML); default: the bundled cell {DEFAULT_GRAPH.name}")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--json", metavar="OUT", help="write the run summary as JSON (CONTRACTS.md section 6)")
    p.add_argument("--timeline", type=float, default=10.0, metavar="S",
                   help="the summary's timeline: resident memory and latency every S seconds, and their drift "
                        "between the first and the last 5 minutes (default 10)")
    p.add_argument("--inproc", action="store_true", help="run all nodes as threads of this one process")
    p.add_argument("--host", metavar="NAME", help="run only the nodes placed on this host (multi-host cells)")
    p.add_argument("--quiet", action="store_true", help="no periodic table (the summary is still printed)")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, metavar="PORT",
                   help="also serve the graph live to Foxglove at ws://localhost:PORT (default 8765)")
    p.set_defaults(func=run_graph_cmd)

    r = sub.add_parser("router", help="run a Zenoh router (the alternative is eclipse-zenoh's zenohd)",
                       description="Run a Zenoh router for a multi-host cell. --config takes a Zenoh JSON5 "
                                   "config (the same file zenohd -c takes: auth, access control, TLS).")
    r.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447, loopback only, unless "
                        "--config sets one); another host's address without TLS and access control is warned about")
    r.add_argument("--config", metavar="FILE", help="Zenoh JSON5 config file")
    r.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    r.set_defaults(func=run_router_cmd)


def run_graph_cmd(args: argparse.Namespace) -> int:
    import signal

    from weldseam.errors import InputError, UsageError
    from weldseam.graph import GraphFatalError, Supervisor, load_graph

    path = args.graph or str(DEFAULT_GRAPH)
    graph = load_graph(path)
    if args.duration is not None and args.duration <= 0:
        raise UsageError("--duration must be a positive number of seconds")
    if args.host is not None:
        hosts = set(graph.hosts) | {n.host for n in graph.nodes.values() if n.host}
        if args.host not in hosts:
            raise InputError(f"no host {args.host!r} in the graph (hosts: {', '.join(sorted(hosts)) or 'none'})",
                             path)
    if args.json:
        out_dir = Path(args.json).resolve().parent
        if not out_dir.is_dir():
            raise InputError("output folder does not exist", out_dir)
    if not args.timeline > 0:
        raise UsageError("--timeline must be a positive number of seconds")
    sup = Supervisor(graph, host=args.host, inproc=args.inproc, duration_s=args.duration, quiet=args.quiet,
                     timeline_s=args.timeline)
    viewer = None
    if args.foxglove is not None:  # weldseam.recording.live: taps the supervisor's session, every key of the graph
        from weldseam.recording.live import GraphViewer

        viewer = GraphViewer(lambda: getattr(getattr(sup, "_bus", None), "session", None), graph.prefix,
                             port=args.foxglove, log=sup.log)
    previous = {s: signal.signal(s, sup.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = sup.run()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if viewer is not None:
            viewer.close()
    print(f"summary after {summary['duration_s']:.1f} s")
    print(sup.stats.table())
    if summary.get("end_to_end_ms_p50") is not None:
        print(f"end to end: p50 {summary['end_to_end_ms_p50']:.2f} ms, p99 {summary['end_to_end_ms_p99']:.2f} ms")
    drift = summary.get("drift", {})
    if "first" in drift:
        f, la = drift["first"], drift["last"]

        def fmt(v, unit=""):
            return "-" if v is None else f"{v:.1f}{unit}"

        print(f"drift ({drift['window_s']:.0f} s windows from {f['from_s']:.0f} s and {la['from_s']:.0f} s): "
              f"resident memory {fmt(f['rss_mb_median'])} -> {fmt(la['rss_mb_median'])} MB "
              f"({fmt(drift['rss_drift_pct'], ' %')}), end-to-end p99 {fmt(f['end_to_end_ms_p99'])} -> "
              f"{fmt(la['end_to_end_ms_p99'])} ms ({fmt(drift['end_to_end_p99_drift_pct'], ' %')})")
    if "lost_reliable" in summary:
        print(f"lost reliable messages: {summary['lost_reliable']['total']}")
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, summary)
    if sup.fatal:
        raise GraphFatalError(sup.fatal)
    return 0


def run_router_cmd(args: argparse.Namespace) -> int:
    from weldseam.graph.router import run_router

    return run_router(listen=args.listen, config=args.config, duration_s=args.duration)
