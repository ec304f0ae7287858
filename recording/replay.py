"""Publish a recording's graph channels back into the graph (``weldseam replay``).

Each message goes out at ``t0 + (log_time - first_log_time) / rate`` on a monotonic
clock (absolute deadlines, so lateness never accumulates); ``rate = 0`` publishes as
fast as Zenoh takes them. The payload is the recorded bytes, untouched: the graph
sees the stamps, sequence numbers and intrinsics it saw live.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator

from weldseam.errors import InputError
from weldseam.recording import schemas
from weldseam.recording.reader import RecordedMessage, Recording


@dataclass(frozen=True)
class ReplayOptions:
    """rate: playback speed (1 = as recorded, 2 = twice as fast, 0 = no waiting).
    start_s/end_s: window in seconds from the recording's first message (end exclusive).
    topics: topic names or key expressions (``camera/**``); None = every graph channel.
    loop: start over at the end until stopped.
    restamp: give each message the time it is sent as its ``stamp`` (everything else stays
        as recorded), so latencies measured downstream mean something; off = bit for bit.
    """

    rate: float = 1.0
    loop: bool = False
    start_s: float | None = None
    end_s: float | None = None
    topics: tuple[str, ...] | None = None
    restamp: bool = False

    def __post_init__(self) -> None:
        if not (self.rate >= 0):
            raise InputError(f"--rate must be >= 0, got {self.rate}")
        if self.start_s is not None and self.start_s < 0:
            raise InputError(f"--start must be >= 0 s, got {self.start_s}")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise InputError(f"--end ({self.end_s} s) must come after --start ({self.start_s} s)")


@dataclass
class ReplayStats:
    messages: int = 0
    loops: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    late_ms: list[float] = field(default_factory=list)
    truncated: str | None = None

    def summary(self) -> dict[str, Any]:
        late = sorted(self.late_ms)
        pick = (lambda q: round(late[min(len(late) - 1, int(q * len(late)))], 3)) if late else (lambda q: None)
        return {"messages": self.messages, "loops": self.loops, "topics": dict(self.topics),
                "late_ms_p50": pick(0.5), "late_ms_p99": pick(0.99), "truncated": self.truncated}


def recorded_cell(rec: Recording) -> str | None:
    return rec.metadata().get(schemas.METADATA_NAME, {}).get("cell")


def first_log_time(rec: Recording) -> int | None:
    if rec.indexed and rec.summary.statistics is not None and rec.summary.statistics.message_count:
        return rec.summary.statistics.message_start_time
    return next((m.log_time for m in rec.messages()), None)


def graph_messages(rec: Recording, options: ReplayOptions) -> Iterator[RecordedMessage]:
    """The graph-channel messages ``options`` select, in log-time order."""
    t_first = first_log_time(rec)
    if t_first is None:
        return
    start_ns = None if options.start_s is None else t_first + int(options.start_s * 1e9)
    end_ns = None if options.end_s is None else t_first + int(options.end_s * 1e9)
    for m in rec.messages(options.topics, start_ns=start_ns, end_ns=end_ns):
        if schemas.META_KEY in m.channel.metadata or schemas.META_ABSOLUTE_KEY in m.channel.metadata:
            yield m


def paced(messages: Iterator[RecordedMessage], rate: float, stop: threading.Event | None = None,
          clock: Callable[[], int] = time.monotonic_ns,
          sleep: Callable[[float], None] = time.sleep) -> Iterator[tuple[RecordedMessage, float]]:
    """Yield each message at its recorded offset divided by ``rate``, with its lateness (ms)."""
    t0 = None
    first = None
    for m in messages:
        if stop is not None and stop.is_set():
            return
        if t0 is None:
            t0, first = clock(), m.log_time
        if rate > 0:
            due = t0 + int((m.log_time - first) / rate)
            while True:
                wait = due - clock()
                if wait <= 0:
                    break
                if stop is not None and stop.is_set():
                    return
                sleep(min(wait / 1e9, 0.05))
            yield m, (clock() - due) / 1e6
        else:
            yield m, 0.0


def open_playable(path: str, topics: tuple[str, ...] | None = None):
    """A weldseam recording, or a rosbag2 bag's frames (one topic: the only one, or ``topics[0]``)."""
    from weldseam.recording.ros2_bag import is_ros2_bag

    if not is_ros2_bag(path):
        return Recording(path)
    from weldseam.recording.ros2_replay import BagFrames

    topics = topics or ()
    if len(topics) > 1:
        raise InputError("a ROS 2 bag plays one frame topic; give one with --topics", path)
    return BagFrames(path, topics[0] if topics else None)


class Replayer:
    """Publishes ``path`` into ``session``; use :meth:`run` (blocking) then :meth:`close`.

    ``path`` is a weldseam recording (its graph channels, byte for byte) or a rosbag2 bag
    (its frames as ``weldseam/frame`` messages on ``camera/frame``)."""

    def __init__(self, session: Any, path: str | os.PathLike, *, cell: str | None = None,
                 options: ReplayOptions = ReplayOptions()):
        self.session = session
        self.path = os.fspath(path)
        self.options = options
        self.recording = open_playable(self.path, options.topics)
        if not isinstance(self.recording, Recording):
            self.options = replace(options, topics=None)  # the bag's frame topic is chosen already
        self.cell = cell or recorded_cell(self.recording) or schemas.DEFAULT_CELL
        self._publishers: dict[str, Any] = {}
        self.stats = ReplayStats()

    def keys(self) -> list[str]:
        """Zenoh keys this replay publishes on (from the summary, or a scan)."""
        from mcap.records import Channel

        from weldseam.recording.ros2_replay import BagFrames

        if isinstance(self.recording, BagFrames):
            return self.recording.keys(self.cell)
        if self.recording.indexed:
            chans = list(self.recording.summary.channels.values())
        else:
            chans = [r for r, _ in self.recording._scan() if isinstance(r, Channel)]
        out = []
        for ch in chans:
            key = schemas.key_for_channel(dict(ch.metadata), self.cell)
            if key is None:
                continue
            if self.options.topics is not None and not any(
                    schemas.topic_matches(ch.topic, p) or ch.topic == p for p in self.options.topics):
                continue
            if key not in out:
                out.append(key)
        return out

    def publisher(self, key: str, encoding: str | None = None) -> Any:
        import zenoh

        pub = self._publishers.get(key)
        if pub is None:
            kw: dict[str, Any] = dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            if encoding:
                kw["encoding"] = zenoh.Encoding(encoding)
            pub = self._publishers[key] = self.session.declare_publisher(key, **kw)
        return pub

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Declare the publishers and wait until any has a matching subscriber."""
        pubs = [self.publisher(k) for k in self.keys()]
        deadline = time.monotonic() + timeout_s
        while pubs:
            if any(p.matching_status.matching for p in pubs):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return False

    def run(self, stop: threading.Event | None = None, on_message: Callable[[RecordedMessage], None] | None = None
            ) -> ReplayStats:
        while True:
            n_before = self.stats.messages
            for m, late in paced(graph_messages(self.recording, self.options), self.options.rate, stop):
                key = schemas.key_for_channel(dict(m.channel.metadata), self.cell)
                pub = self.publisher(key, m.channel.metadata.get(schemas.META_ZENOH_ENCODING))
                pub.put(_restamped(m.data) if self.options.restamp else m.data)
                self.stats.messages += 1
                self.stats.topics[m.topic] = self.stats.topics.get(m.topic, 0) + 1
                if self.options.rate > 0:
                    self.stats.late_ms.append(late)
                if on_message is not None:
                    on_message(m)
            if self.recording.truncation is not None:
                self.stats.truncated = self.recording.truncation.describe()
            self.stats.loops += 1
            if not self.options.loop or self.stats.messages == n_before or (stop is not None and stop.is_set()):
                return self.stats

    def close(self) -> None:
        from weldseam.graph import undeclare_all  # the graph package only once a replay publishes

        undeclare_all(self._publishers.values())
        self._publishers.clear()
        self.recording.close()



def _restamped(data: bytes) -> bytes:
    """``data`` with the graph message's stamp set to now (bytes that do not decode pass as they are)."""
    from weldseam.graph.message import MessageError, decode, encode

    try:
        msg = decode(data)
    except MessageError:
        return data
    msg.stamp = time.time_ns()
    return encode(msg)
