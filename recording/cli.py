"""``weldseam record`` and ``weldseam replay``."""

from __future__ import annotations

import argparse
import sys


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell", default=None,
                   help="cell name: key expressions live under weldseam/<cell>/ (record: default 'default'; "
                        "replay: default the recorded cell)")
    p.add_argument("--config", metavar="ZENOH_CONFIG", help="Zenoh session config (JSON5); default Zenoh's own")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; turns multicast "
                        "scouting off)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; turns multicast scouting off)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record the graph's topics to an MCAP file that Foxglove opens",
                       description="Tap the graph's topics over Zenoh and write them to MCAP: the graph "
                                   "messages byte for byte plus Foxglove views (depth image, calibration, "
                                   "cloud, seam path, poses); with --profile ros2, a rosbag2 bag folder of "
                                   "standard ROS 2 messages instead. Stop with Ctrl-C or --duration.")
    p.add_argument("out", metavar="OUT.mcap", help="recording to write (written as it grows, so a killed "
                                                   "recorder leaves a readable file); a new folder with "
                                                   "--profile ros2")
    p.add_argument("--topics", nargs="+", metavar="KEYEXPR",
                   help="key expressions to record, relative to weldseam/<cell>/ (e.g. camera/** seam/*) "
                        "or absolute (weldseam/...); default everything of the cell")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--chunk-size", type=int, default=1 << 20, metavar="BYTES",
                   help="uncompressed chunk size (default 1 MiB)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="chunk compression")
    p.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="close a chunk after at most S seconds: what a crash can lose (default 1 s)")
    # (argparse declarations: shaped like every command's options, e.g. seam/cli.py; nothing to share.)
    p.add_argument("--cloud-stride", type=int, default=2, metavar="N",
                   help="Foxglove cloud view keeps every N-th pixel row and column (default 2)")
    p.add_argument("--cloud-rate", type=float, default=10.0, metavar="HZ",
                   help="at most HZ cloud views per second and camera (default 10; depth images keep every frame)")
    p.add_argument("--no-views", action="store_true", help="record the graph channels only (no Foxglove views)")
    p.add_argument("--profile", choices=("foxglove", "ros2"), default="foxglove",
                   help="foxglove (default): an MCAP file of graph bytes + Foxglove views; ros2: a rosbag2 bag "
                        "folder OUT (MCAP, CDR, metadata.yaml) of standard ROS 2 messages that ros2 bag play reads")
    p.add_argument("--calibration", metavar="MODEL.json",
                   help="with --profile ros2: write this calibration model as /tf_static (robot_base -> camera)")
    _zenoh_args(p)
    p.set_defaults(func=run_record)

    p = sub.add_parser("replay", help="publish a recording back into the graph with its recorded timing",
                       description="Publish a recording's graph channels over Zenoh, byte for byte, with the "
                                   "recorded timing (scaled by --rate).")
    p.add_argument("file", metavar="IN.mcap", help="recording to play")
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="speed factor (default 1; 0 = as fast as possible)")
    p.add_argument("--loop", action="store_true", help="start over at the end until Ctrl-C")
    p.add_argument("--start", type=float, metavar="S", help="begin S seconds into the recording")
    p.add_argument("--end", type=float, metavar="S", help="stop S seconds into the recording")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="topics or key expressions to play (e.g. /camera/frame or camera/**); default all")
    p.add_argument("--restamp", action="store_true",
                   help="stamp each message with the time it is sent (default: the recorded stamps, bit for bit)")
    p.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="wait up to S seconds for a subscriber before the first message (default 2)")
    p.add_argument("--json", metavar="OUT", help="write what was played (counts, lateness) as JSON")
    _zenoh_args(p)
    p.set_defaults(func=run_replay)

    p = sub.add_parser("foxglove", help="serve the graph's topics live to Foxglove (WebSocket)",
                       description="Subscribe to the graph's topics over Zenoh and serve them over the "
                                   "Foxglove WebSocket protocol: open Foxglove, connect to ws://HOST:PORT.")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 serves other machines, unauthenticated)")
    p.add_argument("--topics", nargs="+", metavar="KEYEXPR", help="key expressions to show (as for record)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--cloud-stride", type=int, default=2, metavar="N",
                   help="cloud view keeps every N-th pixel row and column (default 2)")
    p.add_argument("--cloud-rate", type=float, default=10.0, metavar="HZ",
                   help="at most HZ cloud views per second and camera (default 10)")
    _zenoh_args(p)
    p.set_defaults(func=run_foxglove)


def _positive(name: str, value) -> None:
    from weldseam.errors import UsageError

    if value is not None and not value > 0:
        raise UsageError(f"{name} must be > 0, got {value}")


def run_record(args: argparse.Namespace) -> int:
    import os
    import signal
    import threading

    from weldseam.errors import InputError
    from weldseam.recording import schemas
    from weldseam.recording._zenoh import open_session
    from weldseam.recording.record import Recorder, resolve_key_exprs
    from weldseam.recording.views import ViewOptions

    _positive("--duration", args.duration)
    _positive("--chunk-size", args.chunk_size)
    _positive("--flush-interval", args.flush_interval)
    _positive("--cloud-stride", args.cloud_stride)
    _positive("--cloud-rate", args.cloud_rate)
    parent = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(parent):
        raise InputError("output folder does not exist", parent)
    calibration = None
    if args.profile == "ros2":
        if os.path.exists(args.out):
            raise InputError("already exists (--profile ros2 writes a new bag folder)", args.out)
        if args.calibration:
            from weldseam.calib import load_model

            calibration = load_model(args.calibration)
    else:
        if os.path.isdir(args.out):
            raise InputError("is a folder", args.out)
        if args.calibration:
            from weldseam.errors import UsageError

            raise UsageError("--calibration needs --profile ros2 (it is written as /tf_static)")
    cell = args.cell or schemas.DEFAULT_CELL
    keys = resolve_key_exprs(args.topics, cell)
    session = open_session(args.config, connect=args.connect, listen=args.listen)
    stop = threading.Event()
    # Ctrl-C and SIGTERM both end the recording (as `weldseam run` handles them): set explicitly,
    # a recorder started from a non-interactive shell's background job inherits SIGINT ignored
    # and would never stop on it.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            recorder = Recorder(session, args.out, cell=cell, key_exprs=keys,
                                views=None if args.no_views else ViewOptions(cloud_stride=args.cloud_stride,
                                                                             cloud_max_rate_hz=args.cloud_rate),
                                chunk_size=args.chunk_size, compression=args.compression,
                                flush_interval_s=args.flush_interval, profile=args.profile,
                                calibration=calibration)
        except OSError as exc:
            raise InputError(exc.strerror or str(exc), args.out) from None
        try:
            recorder.start()
            sys.stderr.write(f"recording {' '.join(keys)} to {args.out}"
                             + (f" for {args.duration:g} s" if args.duration else " (Ctrl-C to stop)") + "\n")
            sys.stderr.flush()
            progress = None
            if sys.stderr.isatty():
                def progress(stats):
                    sys.stderr.write(f"\r  {stats.messages} messages, {stats.bytes / 1e6:.1f} MB ")
                    sys.stderr.flush()
            try:
                stats = recorder.run(args.duration, stop, progress)
            except OSError as exc:  # disk full, disk gone: keep what is written, say so
                from weldseam.errors import WeldseamError

                raise WeldseamError(f"{args.out}: cannot write ({exc.strerror or exc}); the file holds what "
                                    f"was written before") from None
        finally:
            try:
                recorder.close()
            except OSError:
                pass  # already reported; the closed chunks stay readable
    finally:
        session.close()
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    print(f"wrote {args.out}: {stats.messages} messages on {len(stats.topics)} topics, "
          f"{stats.bytes / 1e6:.1f} MB of graph data in {stats.duration_s:.1f} s")
    for topic, n in sorted(stats.topics.items()):
        print(f"  {topic:<32} {n:>8}")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    import signal
    import threading

    from weldseam.recording._zenoh import open_session
    from weldseam.recording.replay import Replayer, ReplayOptions

    if args.wait is not None and args.wait < 0:
        from weldseam.errors import UsageError

        raise UsageError(f"--wait must be >= 0, got {args.wait}")
    options = ReplayOptions(rate=args.rate, loop=args.loop, start_s=args.start, end_s=args.end,
                            topics=tuple(args.topics) if args.topics else None, restamp=args.restamp)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    replayer = Replayer(None, args.file, cell=args.cell, options=options)  # opens (and checks) the file first
    session = None
    try:
        keys = replayer.keys()
        if not keys:
            replayer.recording.warn_if_truncated()
            from weldseam.errors import InputError

            what = "the selected topics" if args.topics else "this recording"
            raise InputError(f"no graph channels to replay in {what} (see weldseam info)", args.file)
        session = replayer.session = open_session(args.config, connect=args.connect, listen=args.listen)
        if args.wait and not replayer.wait_for_subscribers(args.wait):
            sys.stderr.write(f"warning: no subscriber after {args.wait:g} s; publishing anyway\n")
        sys.stderr.write(f"replaying {args.file} on {' '.join(keys)} at rate {args.rate:g}"
                         + (" (looping)" if args.loop else "") + "\n")
        sys.stderr.flush()
        interrupted = False
        try:
            stats = replayer.run(stop)
        except KeyboardInterrupt:
            stats, interrupted = replayer.stats, True
    finally:
        replayer.close()
        if session is not None:
            session.close()
    s = stats.summary()
    if s["messages"] == 0 and not (interrupted or stop.is_set()):
        from weldseam.errors import InputError

        why = stats.truncated or "no readable message in the selected range"
        raise InputError(f"nothing to replay: {why}", args.file)
    if stats.truncated:
        sys.stderr.write(f"warning: {args.file}: {stats.truncated}\n")
    late = "" if s["late_ms_p50"] is None else f", late p50 {s['late_ms_p50']:.2f} ms p99 {s['late_ms_p99']:.2f} ms"
    print(f"replayed {s['messages']} messages ({s['loops']} pass{'es' if s['loops'] != 1 else ''}){late}")
    for topic, n in sorted(s["topics"].items()):
        print(f"  {topic:<32} {n:>8}")
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, {"file": args.file, "cell": replayer.cell, "rate": args.rate, **s})
    return 0


def run_foxglove(args: argparse.Namespace) -> int:
    import signal
    import threading

    from weldseam.recording import schemas
    from weldseam.recording._zenoh import open_session
    from weldseam.recording.live import FoxgloveLive, ZenohFoxgloveBridge
    from weldseam.recording.record import resolve_key_exprs
    from weldseam.recording.views import ViewOptions

    _positive("--duration", args.duration)
    _positive("--cloud-stride", args.cloud_stride)
    _positive("--cloud-rate", args.cloud_rate)
    if not 0 <= args.port < 65536:
        from weldseam.errors import UsageError

        raise UsageError(f"--port must be 0..65535, got {args.port}")
    cell = args.cell or schemas.DEFAULT_CELL
    keys = resolve_key_exprs(args.topics, cell)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    live = FoxgloveLive(host=args.host, port=args.port,
                        views=ViewOptions(cloud_stride=args.cloud_stride, cloud_max_rate_hz=args.cloud_rate))
    try:
        session = open_session(args.config, connect=args.connect, listen=args.listen)
        try:
            bridge = ZenohFoxgloveBridge(session, live, keys, schemas.key_prefix(cell))
            sys.stderr.write(f"serving {' '.join(keys)} to Foxglove at ws://{args.host}:{live.port}\n")
            sys.stderr.flush()
            try:
                stop.wait(args.duration)
            except KeyboardInterrupt:
                pass
            finally:
                bridge.close()
        finally:
            session.close()
    finally:
        live.close()
    print(f"served {live.published} Foxglove messages")
    return 0
