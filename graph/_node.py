"""The node API: a :class:`Node` is a plain loop over the messages on its inputs.

The loop is :meth:`Node.run`, as in dora-rs: ``for port, msg in io: ...`` takes
the messages in arrival order until the node is asked to stop, and
``io.recv(timeout)`` is the same loop with a tick, for a node that also acts on
its own clock (a camera, a replay, the robot's control tick, the recorder's
flush, the score's report). There is one model and two ways to write it:

- a node that only reacts to messages overrides :meth:`Node.on_input`: the default
  ``run`` is the plain loop with ``on_input`` as its body;
- a node with its own clock overrides ``run`` and handles each message in that
  loop; it has no ``on_input``, since nothing but the default loop calls it.

Either way one thread runs the loop. The watchdog's :meth:`Node.on_stale` and
:meth:`Node.on_fresh` are called from inside ``recv``, on that thread, between two
messages, so a node's state needs no lock against them.

A node declares its ports and their QoS as class attributes and gets a
:class:`NodeIO` from the runtime::

    class Doubler(Node):
        inputs = {"frame": "latest"}
        outputs = {"frame": "latest"}

        def on_input(self, port, msg, io):
            depth = msg.arrays["depth"] * 2.0
            io.send("frame", Message("weldseam/depth", stamp=msg.stamp, arrays={"depth": depth}))

``NodeIO.send`` fills ``seq`` per output port and keeps ``stamp``, so a message
carries the capture time of the frame it came from all the way to the robot
command (that is how end-to-end latency is measured). Input arrays are
read-only views of the received buffer: copy before changing them.
"""

from __future__ import annotations

import collections
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

from weldseam.graph._qos import LATEST, RELIABLE, RELIABLE_QUEUE
from weldseam.graph.message import Message, MessageError, decode, loan_message

#: Exit status of a node process that failed with :class:`FatalNodeError` (sysexits' EX_CONFIG).
EXIT_FATAL = 78

_ATTACHMENT = struct.Struct("<q")  # send time (ns), followed by the publisher's name in UTF-8


class FatalNodeError(Exception):
    """A failure that restarting cannot fix: no camera attached, an impossible parameter.

    Raise it from ``__init__``, ``start`` or ``run``; the supervisor does not
    restart the node but stops the whole graph with this one line.
    """


@dataclass(frozen=True)
class InputSpec:
    """One connected input: the key expression it subscribes to and its QoS.

    ``timeout_s`` arms the input's watchdog: when no message arrived for that long
    the input is *stale* and the node's ``on_stale`` runs (``on_fresh`` when data comes back).
    """

    key: str
    qos: str = LATEST
    timeout_s: float | None = None


@dataclass(frozen=True)
class OutputSpec:
    key: str
    qos: str = RELIABLE


class Node:
    """Base class of graph nodes: ``run`` is the node's loop; the default loop's body is ``on_input``."""

    #: input port -> QoS ("latest" | "reliable")
    inputs: Mapping[str, str] = {}
    #: output port -> QoS ("latest" | "reliable")
    outputs: Mapping[str, str] = {}
    #: input port -> watchdog timeout in seconds (the graph file's ``timeout_s`` overrides it)
    watchdog: Mapping[str, float] = {}

    def __init__(self, **params: Any) -> None:
        self.params = params

    @classmethod
    def check_params(cls, params: Mapping[str, Any]) -> None:
        """Validate parameter values when the graph file is loaded, before any process starts.

        Raise FatalNodeError, InputError or ValueError with what is wrong. Must be cheap
        and touch no device; the default accepts anything the signature accepts.
        """

    def start(self, io: "NodeIO") -> None:
        """Called once before ``run``; open devices here (raise FatalNodeError if absent)."""

    def on_input(self, port: str, msg: Message, io: "NodeIO") -> None:
        """The default ``run``'s body, once per message; a node that overrides ``run`` does not use it."""

    def on_stale(self, port: str, io: "NodeIO") -> None:
        """An input with a watchdog got no message for ``timeout_s`` (e.g. stop the motion); runs
        inside ``recv``, on the loop's thread."""

    def on_fresh(self, port: str, io: "NodeIO") -> None:
        """A stale input (or one never heard from) received a message again; runs inside ``recv``."""

    def run(self, io: "NodeIO") -> None:
        """Default: a plain loop over incoming messages until the node is asked to stop."""
        for port, msg in io:
            self.on_input(port, msg, io)

    def stop(self) -> None:
        """Called once after ``run`` returned (release devices here)."""


class _Input:
    """Receive-side state of one input port (guarded by NodeIO's condition)."""

    def __init__(self, port: str, spec: InputSpec):
        self.port = port
        self.spec = spec
        self.latest: tuple[Any, Any, int] | None = None  # (payload, attachment, arrival ns)
        self.queue: collections.deque = collections.deque()
        self.received = 0
        self.consumed = 0
        self.overwritten = 0
        self.overwritten_since_take = 0
        self.malformed = 0
        self.gaps = 0
        self.last_seq: dict[str, int] = {}
        self.last_rx_mono: float | None = None
        self.stale = True  # nothing heard yet
        self.stale_events = 0
        self.malformed_logged_mono = -1e9
        self.age_ms: list[float] = []
        self.hop_ms: list[float] = []

    def pending(self) -> bool:
        return self.latest is not None or bool(self.queue)


class NodeIO:
    """What a running node sees of the graph: its inputs, outputs, parameters and clock.

    Iterate (``for port, msg in io``) or call :meth:`recv`; both end / return None once
    the node is asked to stop. Thread-safe: ``send`` may be called from any thread.
    """

    def __init__(self, name: str, node: Node | None, bus, inputs: Mapping[str, InputSpec],
                 outputs: Mapping[str, OutputSpec], params: Mapping[str, Any] | None = None,
                 log: Callable[[str], None] | None = None, clock_ns: Callable[[], int] = time.time_ns):
        self.name = name
        self.params = dict(params or {})
        self._node = node
        self._bus = bus
        self._clock_ns = clock_ns
        self._log = log or (lambda text: sys.stderr.write(f"[{name}] {text}\n"))
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._order: collections.deque[str] = collections.deque()
        self._inputs = {p: _Input(p, s) for p, s in inputs.items()}
        self._armed = any(s.timeout_s is not None for s in inputs.values())  # any watchdog at all
        self._outputs = dict(outputs)
        self._seq = {p: 0 for p in outputs}
        self._sent = {p: 0 for p in outputs}
        self._out_age_ms: dict[str, list[float]] = {p: [] for p in outputs}
        self._extra: dict[str, Any] = {}
        self._source = name.encode()
        self._publishers = {p: bus.publisher(s.key, s.qos, name) for p, s in outputs.items()}
        self._subs = [bus.subscribe(s.key, s.qos, self._deliverer(p)) for p, s in inputs.items()]
        self.started_ns = clock_ns()
        #: monotonic s of the node's last call into its io (recv, send, wait): its progress
        self.last_progress = time.monotonic()
        self._upstream_down: Callable[[], dict[str, str]] = dict
        #: (arrival ns, publisher's send ns or None) of the message ``recv`` returned last
        self.last_timing: tuple[int, int | None] = (0, None)

    # -- receiving ---------------------------------------------------------------------
    def _deliverer(self, port: str):
        inp = self._inputs[port]

        def deliver(payload: Any, attachment: Any = None) -> None:
            arrival = self._clock_ns()
            with self._cond:
                inp.received += 1
                if inp.spec.qos == LATEST:
                    if inp.latest is not None:
                        inp.overwritten += 1
                        inp.overwritten_since_take += 1
                    else:
                        self._order.append(port)
                    inp.latest = (payload, attachment, arrival)
                else:
                    while len(inp.queue) >= RELIABLE_QUEUE and not self._stop.is_set():
                        self._cond.wait(0.1)  # back-pressure: the publisher waits, nothing is lost
                    inp.queue.append((payload, attachment, arrival))
                    self._order.append(port)
                self._cond.notify_all()

        return deliver

    def _take(self) -> tuple[_Input, Any, Any, int, int] | None:
        """Pop the next pending message (with the lock held): (input, payload, attachment, arrival, replaced)."""
        while self._order:
            port = self._order.popleft()
            inp = self._inputs[port]
            if inp.spec.qos == LATEST:
                if inp.latest is None:
                    continue
                item, inp.latest = inp.latest, None
            else:
                if not inp.queue:
                    continue
                item = inp.queue.popleft()
                self._cond.notify_all()
            replaced, inp.overwritten_since_take = inp.overwritten_since_take, 0
            return (inp, *item, replaced)
        return None

    def recv(self, timeout: float | None = None) -> tuple[str, Message] | None:
        """Next ``(port, message)``; None after ``timeout`` seconds or when stopping.

        Malformed messages are logged, counted and skipped here. Watchdog
        transitions run the node's ``on_stale``/``on_fresh`` before this returns.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self.last_progress = time.monotonic()
            with self._cond:
                item = None if self._stop.is_set() else self._take()
                if item is None and not self._stop.is_set():
                    wait = self._watchdog_wait()
                    if deadline is not None:
                        left = deadline - time.monotonic()
                        if left <= 0:
                            wait = 0.0
                        else:
                            wait = left if wait is None else min(wait, left)
                    if wait is None or wait > 0:
                        self._cond.wait(wait)
                    item = None if self._stop.is_set() else self._take()
            self._check_watchdogs()
            if self._stop.is_set():
                return None
            if item is not None:
                msg = self._accept(*item)
                if msg is not None:
                    return item[0].port, msg
                continue
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def __iter__(self) -> Iterator[tuple[str, Message]]:
        while True:
            got = self.recv()
            if got is None:
                return
            yield got

    def _accept(self, inp: _Input, payload: Any, attachment: Any, arrival_ns: int, replaced: int) -> Message | None:
        data = payload if isinstance(payload, (bytes, bytearray, memoryview)) else payload.to_bytes()
        source, sent_ns = _parse_attachment(attachment)
        try:
            msg = decode(data)
        except MessageError as exc:
            with self._cond:
                inp.malformed += 1
                n = inp.malformed
            now = time.monotonic()
            if now - inp.malformed_logged_mono > 5.0 or n == 1:
                inp.malformed_logged_mono = now
                self.log(f"dropped a malformed message on input {inp.port!r} ({inp.spec.key}): {exc} "
                         f"[{n} so far]")
            return None
        now_ns = self._clock_ns()
        with self._cond:
            inp.consumed += 1
            last = inp.last_seq.get(source)
            if last is not None and msg.seq > last:  # (a smaller seq: the publisher restarted)
                inp.gaps += max(0, msg.seq - last - 1 - replaced)
            inp.last_seq[source] = msg.seq
            inp.last_rx_mono = time.monotonic()
            if msg.stamp > 0:
                inp.age_ms.append((now_ns - msg.stamp) / 1e6)
            if sent_ns is not None:
                inp.hop_ms.append((arrival_ns - sent_ns) / 1e6)
            became_fresh = inp.stale
            inp.stale = False
            self.last_timing = (arrival_ns, sent_ns)
        if became_fresh and inp.spec.timeout_s is not None and self._node is not None:
            self._node.on_fresh(inp.port, self)
        return msg

    # -- watchdog ----------------------------------------------------------------------
    def set_watchdog(self, port: str, timeout_s: float | None) -> None:
        """Require freshness of ``port``: stale after ``timeout_s`` seconds without a message."""
        inp = self._inputs[port]
        inp.spec = InputSpec(inp.spec.key, inp.spec.qos, timeout_s)
        with self._cond:
            self._armed = any(i.spec.timeout_s is not None for i in self._inputs.values())
            self._cond.notify_all()

    def stale(self, port: str) -> bool:
        """True when ``port`` has a watchdog and no message for ``timeout_s`` (or none yet)."""
        inp = self._inputs[port]
        self._check_watchdogs()
        return inp.stale

    def _watchdog_wait(self) -> float | None:
        if not self._armed:
            return None
        waits = []
        now = time.monotonic()
        for inp in self._inputs.values():
            t = inp.spec.timeout_s
            if t is not None and not inp.stale and inp.last_rx_mono is not None:
                waits.append(max(0.0, inp.last_rx_mono + t - now) + 1e-3)
        return min(waits) if waits else None

    def _check_watchdogs(self) -> None:
        if not self._armed:
            return
        went_stale = []
        now = time.monotonic()
        with self._cond:
            for inp in self._inputs.values():
                t = inp.spec.timeout_s
                if t is not None and not inp.stale and inp.last_rx_mono is not None \
                        and now - inp.last_rx_mono > t:
                    inp.stale = True
                    inp.stale_events += 1
                    went_stale.append(inp)
        for inp in went_stale:
            self.log(f"watchdog: input {inp.port!r} stale (no message for {inp.spec.timeout_s:g} s)")
            if self._node is not None:
                self._node.on_stale(inp.port, self)

    # -- sending -----------------------------------------------------------------------
    def send(self, port: str, msg: Message) -> None:
        """Publish ``msg`` on output ``port``: fills ``seq``, keeps ``stamp`` (now if 0)."""
        try:
            pub = self._publishers[port]
        except KeyError:
            raise KeyError(f"node {self.name!r} has no output {port!r} (outputs: {sorted(self._outputs)})") \
                from None
        now = self._clock_ns()
        self.last_progress = time.monotonic()
        with self._cond:
            msg.seq = self._seq[port]
            self._seq[port] += 1
        if msg.stamp <= 0:
            msg.stamp = now
        pub.put(msg)
        with self._cond:
            self._sent[port] += 1
            self._out_age_ms[port].append((self._clock_ns() - msg.stamp) / 1e6)

    def loan(self, port: str, encoding: str, arrays: Mapping[str, tuple[Any, tuple[int, ...]]], *,
             frame_id: str = "camera", meta: Mapping[str, Any] | None = None) -> Message:
        """A message for output ``port`` whose arrays live in its wire buffer (no encode copy).

        ``arrays``: name -> (dtype, shape). Fill them in place, set ``stamp``, ``send``;
        the message may be refilled and sent again after ``send`` returns. Worth it for
        large frames (a 12 MB cloud saves one full copy per hop).
        """
        if port not in self._publishers:
            raise KeyError(f"node {self.name!r} has no output {port!r} (outputs: {sorted(self._outputs)})")
        return loan_message(encoding, arrays, frame_id=frame_id, meta=meta)

    def wait_matched(self, port: str, timeout_s: float = 10.0) -> bool:
        """Wait until a subscriber listens on output ``port`` (or timeout / stop); True if one does.

        A source of reliable messages calls this before its first message: Zenoh keeps
        nothing for late subscribers, so a message sent before anyone listens is gone.
        """
        pub = self._publishers[port]
        deadline = time.monotonic() + timeout_s
        while not pub.matched():
            if time.monotonic() >= deadline or self._stop.wait(0.02):
                return False
        return True

    # -- the rest of the API -----------------------------------------------------------
    @property
    def stopping(self) -> bool:
        """True once the node is asked to stop; a source's ``run`` loops ``while not io.stopping``."""
        return self._stop.is_set()

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``, waking early when asked to stop; return ``stopping``."""
        self.last_progress = time.monotonic()
        return self._stop.wait(seconds)

    def upstream_down(self) -> dict[str, str]:
        """Nodes whose data reaches this one that the supervisor reports dead or hung: ``{name: why}``.

        Cleared when the node's heartbeat comes back (a restart). Empty without a supervisor.
        """
        return self._upstream_down()

    def now_ns(self) -> int:
        """Wall-clock time in ns, the clock of ``Message.stamp`` (sync hosts with NTP/PTP)."""
        return self._clock_ns()

    def log(self, text: str) -> None:
        self._log(text)

    def report(self, **values: Any) -> None:
        """Add JSON-able figures to this node's stats (e.g. ``tracking={...}``)."""
        with self._cond:
            self._extra.update(values)

    def request_stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        self.request_stop()
        for sub in self._subs:
            sub.close()
        for pub in self._publishers.values():
            pub.close()

    @property
    def input_ports(self) -> list[str]:
        return list(self._inputs)

    @property
    def output_ports(self) -> list[str]:
        return list(self._outputs)

    def stats(self, drain: bool = True) -> dict[str, Any]:
        """Counters since start and latency samples since the last drain (for the supervisor)."""
        with self._cond:
            out = {
                "node": self.name,
                "started_ns": self.started_ns,
                "t_ns": self._clock_ns(),
                "inputs": {p: {"key": i.spec.key, "qos": i.spec.qos, "received": i.received,
                               "consumed": i.consumed, "overwritten": i.overwritten, "gaps": i.gaps,
                               "malformed": i.malformed, "stale": i.stale if i.spec.timeout_s else False,
                               "stale_events": i.stale_events, "age_ms": list(i.age_ms),
                               "hop_ms": list(i.hop_ms)}
                           for p, i in self._inputs.items()},
                "outputs": {p: {"key": s.key, "qos": s.qos, "sent": self._sent[p],
                                "age_ms": list(self._out_age_ms[p])}
                            for p, s in self._outputs.items()},
                "extra": dict(self._extra),
            }
            if drain:
                for i in self._inputs.values():
                    i.age_ms.clear()
                    i.hop_ms.clear()
                for v in self._out_age_ms.values():
                    v.clear()
        return out


def make_attachment(source: bytes, send_ns: int) -> bytes:
    return _ATTACHMENT.pack(send_ns) + source


def _parse_attachment(att: Any) -> tuple[str, int | None]:
    if att is None:
        return "", None
    if not isinstance(att, (bytes, bytearray)):
        att = att.to_bytes()
    if len(att) < _ATTACHMENT.size:
        return att.decode("utf-8", "replace"), None
    return att[_ATTACHMENT.size:].decode("utf-8", "replace"), _ATTACHMENT.unpack_from(att)[0]
