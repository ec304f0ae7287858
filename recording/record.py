"""Tap the graph's Zenoh topics and write them to MCAP (``weldseam record``).

Zenoh delivers samples on its own threads; the callback only stamps the arrival time
and queues the payload, and one writer loop (the caller's thread) encodes views and
writes chunks, so a slow disk never stalls Zenoh's reception.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

from weldseam.graph import undeclare_all
from weldseam.recording import schemas
from weldseam.recording.views import ViewOptions
from weldseam.recording.writer import RecordingWriter


def resolve_key_exprs(topics: Sequence[str] | None, cell: str) -> list[str]:
    """Key expressions to subscribe: ``camera/**`` means ``weldseam/<cell>/camera/**``;
    an expression that already starts with ``weldseam/`` is taken as it is."""
    if not topics:
        return [f"{schemas.key_prefix(cell)}/**"]
    out = []
    for t in topics:
        t = t.strip().strip("/")
        if not t:
            continue
        out.append(t if t.startswith(schemas.KEY_PREFIX + "/") else f"{schemas.key_prefix(cell)}/{t}")
    return out


@dataclass
class RecordStats:
    messages: int = 0
    bytes: int = 0
    duration_s: float = 0.0
    topics: dict[str, int] = field(default_factory=dict)


class Recorder:
    """Subscribe to ``key_exprs`` on ``session`` and write every sample to ``output``: an
    MCAP file (``profile="foxglove"``: graph bytes + Foxglove views) or a rosbag2 folder
    (``profile="ros2"``: standard ROS 2 messages, ``calibration`` on ``/tf_static``)."""

    def __init__(self, session: Any, output: str | os.PathLike, *, cell: str = schemas.DEFAULT_CELL,
                 key_exprs: Sequence[str] | None = None, views: ViewOptions | None = ViewOptions(),
                 chunk_size: int = 1 << 20, compression: str = "zstd", flush_interval_s: float = 1.0,
                 metadata: dict[str, str] | None = None, profile: str = "foxglove", calibration: Any = None):
        self.session = session
        self.cell = cell
        self.key_exprs = list(key_exprs or resolve_key_exprs(None, cell))
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        meta = {"cell": cell, "key_exprs": " ".join(self.key_exprs), "tool": "weldseam record",
                "started_ns": str(time.time_ns()), **(metadata or {})}
        if profile == "ros2":
            from weldseam.recording.ros2_writer import Ros2BagWriter

            self.writer = Ros2BagWriter(output, metadata=meta, flush_interval_s=flush_interval_s)
            self.calibration_rms_m = None if calibration is None else \
                self.writer.write_calibration(calibration, time.time_ns())
        elif profile == "foxglove":
            self.writer = RecordingWriter(output, chunk_size=chunk_size, compression=compression,
                                          flush_interval_s=flush_interval_s, views=views, metadata=meta)
        else:
            raise ValueError(f"profile must be foxglove or ros2, got {profile!r}")
        self._subscribers: list[Any] = []
        self.stats = RecordStats()

    def _on_sample(self, sample: Any) -> None:
        self._queue.put((time.time_ns(), str(sample.key_expr), sample.payload.to_bytes(), sample.encoding,
                         sample.timestamp))

    def start(self) -> None:
        for k in self.key_exprs:
            try:
                self._subscribers.append(self.session.declare_subscriber(k, self._on_sample))
            except Exception as exc:
                from weldseam.errors import InputError

                raise InputError(f"bad key expression {k!r} ({exc})") from None

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None,
            progress: Any = None) -> RecordStats:
        """Write samples until ``duration_s`` passes or ``stop`` is set (or KeyboardInterrupt)."""
        t0 = time.monotonic()
        deadline = None if duration_s is None else t0 + duration_s
        next_progress = t0 + 1.0
        try:
            while True:
                now = time.monotonic()
                if (deadline is not None and now >= deadline) or (stop is not None and stop.is_set()):
                    break
                timeout = 0.1 if deadline is None else max(0.0, min(0.1, deadline - now))
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    self.writer.maybe_flush()
                    continue
                self._write(*item)
                if progress is not None and now >= next_progress:
                    progress(self.stats)
                    next_progress = now + 1.0
        finally:
            self.stats.duration_s = time.monotonic() - t0
        return self.stats

    def _write(self, log_time: int, key: str, payload: bytes, encoding: Any, timestamp: Any) -> None:
        topic, meta = schemas.topic_for_key(key, self.cell)
        enc = str(encoding) if encoding is not None else ""
        if enc and enc != "zenoh/bytes":
            meta[schemas.META_ZENOH_ENCODING] = enc
        publish_time = _ntp64_ns(timestamp) if timestamp is not None else None
        self.writer.write_graph_bytes(topic, payload, log_time, publish_time=publish_time, channel_metadata=meta)
        self.stats.messages += 1
        self.stats.bytes += len(payload)
        self.stats.topics[topic] = self.stats.topics.get(topic, 0) + 1

    def close(self) -> None:
        """Undeclare, write what is still queued, and finish the file (summary + footer)."""
        undeclare_all(self._subscribers)
        self._subscribers.clear()
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            self._write(*item)
        self.writer.close()


def _ntp64_ns(ts: Any) -> int | None:
    """A Zenoh HLC timestamp in ns since the Unix epoch (None if it cannot be read)."""
    try:
        t = ts.get_time_as_ntp64()
        return int(t.as_secs()) * 1_000_000_000 + int(t.subsec_nanos())
    except Exception:
        return None
