"""``weldseam bench graph``: per-hop latency and throughput between two processes of one host.

For each payload (a 512x424 float32 depth frame, a 1280x800 float32 xyz cloud)
and shared memory on/off, a subscriber process and this process (the
publisher) run:

- ``30hz``: frames through the graph runtime (``NodeIO.send`` -> ``NodeIO.recv``,
  QoS ``latest`` as a camera topic) at 30 Hz for ``--duration`` seconds;
- ``flat_out``: the same, as fast as the publisher can send;
- ``bare``: the same encoded bytes with a bare Zenoh ``put`` / callback
  subscriber (``payload.to_bytes()``, the least a Python consumer must do) at 30 Hz.

Latency is measured from just before ``send``/``put`` to the moment the consumer
holds the decoded message (the bytes, for bare Zenoh), on one clock. Drops are
sequence gaps plus frames a newer one replaced before the consumer took it.
``main(argv)`` is what ``weldseam bench graph`` calls.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from typing import Any, Sequence

import numpy as np

PAYLOADS = {
    "depth_512x424": ("depth", (424, 512)),
    "cloud_1280x800": ("points", (800, 1280, 3)),
}
_RATE_HZ = 30.0
_FLAT_OUT_MAX_S = 5.0
_BARE_MAX_S = 5.0


def build_parser(prog: str = "weldseam bench graph") -> argparse.ArgumentParser:
    from weldseam.command import ArgumentParser  # usage errors: one line, exit status 2

    p = ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="OUT", help="write one JSON object per (payload, shm, mode) to OUT")
    p.add_argument("--duration", type=float, default=10.0, metavar="S",
                   help="seconds of the 30 Hz run per payload and shm setting (default 10; 60 for the full check)")
    p.add_argument("--payload", action="append", choices=sorted(PAYLOADS), help="only this payload (repeatable)")
    p.add_argument("--shm", choices=("on", "off", "both"), default="both", help="shared memory (default both)")
    p.add_argument("--no-flat-out", action="store_true", help="skip the flat-out runs")
    return p


def main(argv: Sequence[str] | argparse.Namespace | None = None) -> int:
    if isinstance(argv, argparse.Namespace):
        args = build_parser().parse_args([])
        for key, value in vars(argv).items():
            if hasattr(args, key) and value is not None:
                setattr(args, key, value)
    else:
        args = build_parser().parse_args(list(argv) if argv is not None else sys.argv[1:])
    from weldseam.errors import UsageError

    if args.duration <= 0:
        raise UsageError("--duration must be a positive number of seconds")
    if args.json:
        from pathlib import Path

        from weldseam.errors import InputError

        if not Path(args.json).resolve().parent.is_dir():
            raise InputError("output folder does not exist", Path(args.json).resolve().parent)
    payloads = args.payload or list(PAYLOADS)
    shms = {"on": [True], "off": [False], "both": [True, False]}[args.shm]
    results = []
    for payload in payloads:
        for shm in shms:
            results.extend(bench_pair(payload, shm, args.duration, flat_out=not args.no_flat_out))
    print(format_table(results))
    if args.json:
        from weldseam.fileio import write_json_atomic

        write_json_atomic(args.json, results)
    return 0


def format_table(results: list[dict]) -> str:
    rows = [("payload", "MB", "shm", "mode", "p50 ms", "p99 ms", "rate Hz", "drops", "bare p50 ms",
             "overhead", "bare loop p50", "overhead")]
    for r in results:
        over, over_loop = r.get("overhead_vs_bare"), r.get("overhead_vs_bare_loop")
        rows.append((r["payload"], f"{r['bytes'] / 1e6:.2f}", "on" if r["shm"] else "off", r["mode"],
                     _f(r["p50_ms"], 3), _f(r["p99_ms"], 3), _f(r["rate_hz"], 1), str(r["drops"]),
                     _f(r["bare_zenoh_p50_ms"], 3), "-" if over is None else f"{100 * over:+.0f} %",
                     _f(r["bare_zenoh_loop_p50_ms"], 3), "-" if over_loop is None else f"{100 * over_loop:+.0f} %"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths)))
                     for row in rows)


def _f(v: float | None, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _settings(shm: bool, **kw):
    from weldseam.graph._graphfile import ZenohSettings

    return ZenohSettings(mode="peer", shm=shm, shm_pool_mb=64.0, **kw)  # the runtime default


def _message(payload: str, rng: np.random.Generator):
    from weldseam.graph.message import Message

    name, shape = PAYLOADS[payload]
    data = rng.random(shape, dtype=np.float32)
    return Message("weldseam/depth" if name == "depth" else "weldseam/cloud", arrays={name: data})


def bench_pair(payload: str, shm: bool, duration_s: float, *, flat_out: bool = True) -> list[dict[str, Any]]:
    """Run the phases for one (payload, shm) against a fresh subscriber process."""
    from weldseam.graph._node import NodeIO, OutputSpec, make_attachment
    from weldseam.graph._supervisor import free_port
    from weldseam.graph._zenoh import ZenohBus
    from weldseam.graph.message import encode

    port = free_port()
    prefix = f"weldseam/_bench/{os.getpid()}-{port}"
    child = subprocess.Popen([sys.executable, "-m", "weldseam.graph.bench", "--serve", prefix, str(port),
                              "1" if shm else "0"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
    try:
        ready = child.stdout.readline()
        if not ready.startswith("ready"):
            raise RuntimeError(f"bench subscriber failed to start ({ready.strip() or 'no output'})")
        bus = ZenohBus.open(_settings(shm, connect=(f"tcp/127.0.0.1:{port}",)))
        results_box: dict[str, Any] = {}
        got = threading.Event()

        def on_result(sample) -> None:
            results_box.update(json.loads(sample.payload.to_bytes()))
            got.set()

        result_sub = bus.session.declare_subscriber(f"{prefix}/result", on_result)
        io = NodeIO("bench-pub", None, bus, {}, {"frame": OutputSpec(f"{prefix}/frame", "latest")})
        if not io.wait_matched("frame", 20.0):
            raise RuntimeError("bench subscriber never subscribed")
        import zenoh

        bare_pub, bare_loop_pub = (
            bus.session.declare_publisher(f"{prefix}/{k}", congestion_control=zenoh.CongestionControl.DROP,
                                          express=True) for k in ("bare", "bare_loop"))
        ctl = bus.session.declare_publisher(f"{prefix}/ctl", congestion_control=zenoh.CongestionControl.BLOCK)
        rng = np.random.default_rng(0)
        plain = _message(payload, rng)
        name = next(iter(plain.arrays))
        loaned = io.loan("frame", plain.encoding, {name: (np.float32, plain.arrays[name].shape)})
        np.copyto(loaned.arrays[name], plain.arrays[name])
        nbytes = len(encode(plain))
        short = min(duration_s, _BARE_MAX_S)
        phases = [("30hz", _RATE_HZ, duration_s, loaned), ("30hz_encode", _RATE_HZ, short, plain)]
        if flat_out:
            phases.append(("flat_out", 0.0, min(duration_s, _FLAT_OUT_MAX_S), loaned))
        # Warm-up (not scored): a subscriber attaches a new publisher's SHM segment on the first
        # frame (a one-off stall that delays the frames queued behind it), caches fill.
        _settle(ctl, "warmup")
        _publish(lambda: _send_frame(io, loaned, "warmup"), _RATE_HZ, 1.0)
        for phase, rate, secs, msg in phases:
            _settle(ctl, phase)
            _publish(lambda: _send_frame(io, msg, phase), rate, secs)
        data = encode(plain)
        source = b"bench-bare"
        for phase, pub in (("bare", bare_pub), ("bare_loop", bare_loop_pub)):
            _settle(ctl, phase)
            seq = [0]

            def put_bare() -> None:
                pub.put(data, attachment=make_attachment(source, time.time_ns()) + seq[0].to_bytes(8, "little"))
                seq[0] += 1

            _publish(put_bare, _RATE_HZ, short)
        time.sleep(0.3)
        ctl.put(b"done")
        if not got.wait(30.0):
            raise RuntimeError("bench subscriber sent no results")
        result_sub.undeclare()
        io.close()
        bus.close()
    finally:
        try:
            child.wait(10.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    bare = results_box.get("bare", {})
    bare_loop = results_box.get("bare_loop", {})
    out = []
    for phase, rate, secs, _ in phases:
        r = results_box.get(phase, {})
        p50 = r.get("p50_ms")
        out.append({
            "payload": payload, "bytes": nbytes, "shm": shm, "mode": phase,
            "p50_ms": p50, "p99_ms": r.get("p99_ms"), "rate_hz": r.get("rate_hz"), "drops": r.get("drops", 0),
            "drops_overwritten": r.get("overwritten"), "drops_at_s": r.get("gaps_at_s"),
            "shm_fraction": r.get("shm_fraction"),
            "bare_zenoh_p50_ms": bare.get("p50_ms"), "bare_zenoh_p99_ms": bare.get("p99_ms"),
            "bare_zenoh_loop_p50_ms": bare_loop.get("p50_ms"), "bare_zenoh_loop_p99_ms": bare_loop.get("p99_ms"),
            "overhead_vs_bare": _overhead(p50, bare.get("p50_ms")) if phase != "flat_out" else None,
            "overhead_vs_bare_loop": _overhead(p50, bare_loop.get("p50_ms")) if phase != "flat_out" else None,
            "publish": "encode" if phase == "30hz_encode" else "loaned",
            "messages": r.get("n", 0), "sent": r.get("sent"), "duration_s": secs,
            "encode_ms_p50": r.get("encode_ms_p50"), "transport_ms_p50": r.get("transport_ms_p50"),
            "deliver_ms_p50": r.get("deliver_ms_p50"),
            "target_rate_hz": rate or None,
            "first_frame_ms": results_box.get("warmup", {}).get("first_frame_ms"),
            "warmup_drops": results_box.get("warmup", {}).get("drops"),
        })
    return out


def _overhead(p50: float | None, bare: float | None) -> float | None:
    return p50 / bare - 1.0 if p50 and bare else None


def _send_frame(io, msg, phase: str) -> None:
    msg.stamp = time.time_ns()
    msg.meta["phase"] = phase
    io.send("frame", msg)


def _settle(ctl, phase: str) -> None:
    ctl.put(phase.encode())
    time.sleep(0.3)


def _publish(fn, rate_hz: float, seconds: float) -> int:
    n = 0
    t0 = time.perf_counter()
    period = 1.0 / rate_hz if rate_hz else 0.0
    while True:
        now = time.perf_counter()
        if now - t0 >= seconds:
            return n
        if period:
            target = t0 + n * period
            if target > now:
                time.sleep(target - now)
        fn()
        n += 1


def serve(prefix: str, port: int, shm: bool) -> int:
    """The subscriber side (a separate process): record latencies per phase until told 'done'."""
    from weldseam.graph._node import InputSpec, NodeIO, _parse_attachment
    from weldseam.graph._zenoh import ZenohBus

    bus = ZenohBus.open(_settings(shm), listen=[f"tcp/127.0.0.1:{port}"])
    lock = threading.Lock()
    phase = ["warmup"]
    lat: dict[str, list[float]] = {}
    parts: dict[str, list[tuple[float, float, float]]] = {}
    overwritten: dict[str, list[int]] = {}
    times: dict[str, list[int]] = {}
    seqs: dict[str, list[int]] = {}
    done = threading.Event()

    def on_ctl(sample) -> None:
        text = sample.payload.to_bytes().decode()
        with lock:
            if text == "done":
                done.set()
            else:
                phase[0] = text

    def bare_sample(sample, mode: str) -> None:
        # A bare subscriber's sample: its latency, arrival and sequence number, while ``mode`` runs.
        b = sample.payload.to_bytes()
        t = time.time_ns()
        att = sample.attachment.to_bytes()
        _, sent = _parse_attachment(att[:-8])
        with lock:
            if phase[0] == mode and b:
                lat.setdefault(mode, []).append((t - sent) / 1e6)
                times.setdefault(mode, []).append(t)
                seqs.setdefault(mode, []).append(int.from_bytes(att[-8:], "little"))

    def on_bare(sample) -> None:
        bare_sample(sample, "bare")

    def bare_loop() -> None:
        # The plain-loop equivalent of a bare subscriber: RingChannel(1) and recv() on our thread.
        while not done.is_set():
            sample = loop_sub.try_recv()
            if sample is None:
                try:
                    sample = loop_sub.recv()
                except Exception:
                    return
            if sample is None or sample.attachment is None:
                continue
            bare_sample(sample, "bare_loop")

    import zenoh

    shm_seen: dict[str, list[int]] = {}

    def on_frame_raw(sample) -> None:
        # How frames travel: a payload in shared memory (as_shm) or over the socket.
        with lock:
            counts = shm_seen.setdefault(phase[0], [0, 0])
            counts[0] += 1
            counts[1] += sample.payload.as_shm() is not None

    ctl_sub = bus.session.declare_subscriber(f"{prefix}/ctl", on_ctl)
    raw_sub = bus.session.declare_subscriber(f"{prefix}/frame", on_frame_raw)
    bare_sub = bus.session.declare_subscriber(f"{prefix}/bare", on_bare)
    loop_sub = bus.session.declare_subscriber(f"{prefix}/bare_loop", zenoh.handlers.RingChannel(1))
    loop_thread = threading.Thread(target=bare_loop, daemon=True)
    loop_thread.start()
    io = NodeIO("bench-sub", None, bus, {"frame": InputSpec(f"{prefix}/frame", "latest")}, {})
    print("ready", flush=True)
    while not done.is_set():
        got = io.recv(timeout=0.1)
        if got is None:
            continue
        _, msg = got
        t = time.time_ns()
        arrival, sent = io.last_timing
        ph = msg.meta.get("phase", "warmup")
        with lock:
            over = io._inputs["frame"].overwritten
            overwritten.setdefault(ph, [over, over])[1] = over
            lat.setdefault(ph, []).append((t - msg.stamp) / 1e6)
            if sent is not None:
                parts.setdefault(ph, []).append(((sent - msg.stamp) / 1e6, (arrival - sent) / 1e6,
                                                 (t - arrival) / 1e6))
            times.setdefault(ph, []).append(t)
            seqs.setdefault(ph, []).append(msg.seq)
    results: dict[str, Any] = {}
    with lock:
        if lat.get("warmup"):
            results["warmup"] = {"first_frame_ms": lat["warmup"][0], "n": len(lat["warmup"]),
                                 "drops": int(np.clip(np.diff(seqs["warmup"]) - 1, 0, None).sum())}
        for ph, values in lat.items():
            if ph == "warmup" or not values:
                continue
            s = np.asarray(seqs[ph])
            t = np.asarray(times[ph])
            gaps = int(np.clip(np.diff(s) - 1, 0, None).sum()) if len(s) > 1 else 0
            gap_idx = np.nonzero(np.diff(s) > 1)[0] + 1 if len(s) > 1 else np.zeros(0, int)
            results[ph] = {
                "n": len(values),
                "p50_ms": float(np.percentile(values, 50)),
                "p99_ms": float(np.percentile(values, 99)),
                "rate_hz": float((len(t) - 1) / ((t[-1] - t[0]) / 1e9)) if len(t) > 1 and t[-1] > t[0] else None,
                "drops": gaps,
                "overwritten": overwritten[ph][1] - overwritten[ph][0] if ph in overwritten else 0,
                "gaps_at_s": [round(float((t[i] - t[0]) / 1e9), 3) for i in gap_idx[:20]],
                "shm_fraction": shm_seen[ph][1] / shm_seen[ph][0] if shm_seen.get(ph, [0])[0] else None,
                "sent": int(s[-1] - s[0] + 1) if len(s) else 0,
            }
            if parts.get(ph):
                pp = np.median(np.asarray(parts[ph]), axis=0)
                results[ph].update(encode_ms_p50=float(pp[0]), transport_ms_p50=float(pp[1]),
                                   deliver_ms_p50=float(pp[2]))
    bus.session.put(f"{prefix}/result", json.dumps(results).encode())
    time.sleep(0.5)
    bus.session.put(f"{prefix}/bare_loop", b"")  # wake the loop thread out of recv()
    loop_thread.join(2.0)
    for sub in (ctl_sub, bare_sub, loop_sub, raw_sub):
        try:
            sub.undeclare()
        except RuntimeError:
            pass
    io.close()
    bus.close()
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "--serve":
        sys.exit(serve(sys.argv[2], int(sys.argv[3]), sys.argv[4] == "1"))
    sys.exit(main())
