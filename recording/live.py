"""Serve graph messages live over the Foxglove WebSocket protocol.

A :class:`FoxgloveLive` runs foxglove-sdk's WebSocket server in its own context and
turns each graph message into the same views a recording holds
(:mod:`weldseam.recording.views`), so Foxglove pointed at ``ws://HOST:PORT`` shows the
cloud, depth image, seam path and poses under the same topic names as in an MCAP
file. Views are computed only while a client subscribes to one of them (the first
message of each topic is always converted, to advertise its channels).
"""

from __future__ import annotations

import time
from typing import Any

from weldseam.graph import undeclare_all
from weldseam.graph.message import Message, MessageError, decode
from weldseam.recording.views import Viewer, ViewOptions

DEFAULT_PORT = 8765


class FoxgloveLive:
    """A Foxglove WebSocket server fed with graph messages.

    host: address to bind; the default 127.0.0.1 serves this machine only, ``0.0.0.0``
        serves every interface (the protocol has no authentication: mind the network).
    port: TCP port, 0 picks a free one (see :attr:`port`).
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int = DEFAULT_PORT, name: str = "weldseam",
                 views: ViewOptions = ViewOptions()):
        import foxglove

        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(name=name, host=host, port=port, context=self._context)
        except Exception as exc:
            from weldseam.errors import InputError

            raise InputError(f"cannot serve Foxglove on {host}:{port} ({exc})") from None
        self.host = host
        self._viewer = Viewer(views)
        self._channels: dict[str, Any] = {}
        self._by_source: dict[str, list[str]] = {}
        self.published = 0

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("127.0.0.1", "0.0.0.0", "::") else self.host
        return f"ws://{host}:{self.port}"

    def _channel(self, topic: str, message: Any):
        ch = self._channels.get(topic)
        if ch is None:
            schema = message.get_schema()
            ch = self._channels[topic] = self._foxglove.Channel(
                topic, schema=schema, message_encoding=schema.encoding, context=self._context)
        return ch

    def wanted(self, topic: str) -> bool:
        """True if ``topic``'s views are new or a client subscribes to one of them."""
        names = self._by_source.get(topic)
        return names is None or any(self._channels[n].has_sinks() for n in names)

    def publish(self, topic: str, msg: Message, log_time: int | None = None) -> int:
        """Send the views of ``msg`` (on ``topic``, such as ``/camera/frame``); returns how many."""
        if not self.wanted(topic):
            return 0
        log_time = time.time_ns() if log_time is None else int(log_time)
        views = self._viewer.views(topic, msg)
        names = self._by_source.setdefault(topic, [])
        for view in views:
            ch = self._channel(view.topic, view.message)
            if view.topic not in names:
                names.append(view.topic)
            ch.log(view.message.encode(), log_time=log_time)
        self.published += len(views)
        return len(views)

    def publish_bytes(self, topic: str, data: bytes | memoryview, log_time: int | None = None) -> int:
        """Like :meth:`publish` for a message still in wire format (undecodable bytes are skipped)."""
        if not self.wanted(topic):
            return 0
        try:
            msg = decode(data)
        except MessageError:
            return 0
        return self.publish(topic, msg, log_time)

    def close(self) -> None:
        for ch in self._channels.values():
            try:
                ch.close()
            except Exception:
                pass
        self._channels.clear()
        self._server.stop()

    def __enter__(self) -> "FoxgloveLive":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class ZenohFoxgloveBridge:
    """Subscribe to graph keys over Zenoh and serve them on a :class:`FoxgloveLive`.

    Live view keeps up rather than queues: the Zenoh callback only keeps the newest
    sample per key, and one worker thread converts whatever is newest, so a slow
    client or a heavy cloud never delays the graph or shows stale frames.
    """

    def __init__(self, session: Any, live: FoxgloveLive, key_exprs: list[str], prefix: str):
        import threading

        self.session, self.live, self.prefix = session, live, prefix
        self._latest: dict[str, tuple[int, bytes]] = {}
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._stop = threading.Event()
        self.dropped = 0
        self._subs = [session.declare_subscriber(k, self._on_sample) for k in key_exprs]
        self._thread = threading.Thread(target=self._work, name="foxglove-bridge", daemon=True)
        self._thread.start()

    def _on_sample(self, sample: Any) -> None:
        from weldseam.recording.schemas import topic_under

        topic = topic_under(str(sample.key_expr), self.prefix)
        if not self.live.wanted(topic):
            return
        with self._lock:
            if topic in self._latest:
                self.dropped += 1
            self._latest[topic] = (time.time_ns(), sample.payload.to_bytes())
        self._event.set()

    def _work(self) -> None:
        import sys

        failed: set[str] = set()
        while not self._stop.is_set():
            if not self._event.wait(0.1):
                continue
            with self._lock:
                batch, self._latest = self._latest, {}
                self._event.clear()
            for topic, (log_time, data) in batch.items():
                try:
                    self.live.publish_bytes(topic, data, log_time)
                except Exception as exc:  # one bad message must not end the live view
                    if topic not in failed:
                        failed.add(topic)
                        sys.stderr.write(f"warning: {topic}: not shown in Foxglove ({type(exc).__name__}: {exc})\n")

    def close(self) -> None:
        undeclare_all(self._subs)
        self._stop.set()
        self._thread.join(timeout=5)


class GraphViewer:
    """``weldseam run --foxglove``: serve a running graph, every key under its prefix.

    The WebSocket server starts at once (a taken port fails before any node starts);
    the Zenoh tap attaches to the session ``session_of()`` returns once it is open
    (the supervisor's own, so it sees whatever the graph's nodes see, shared memory
    and multi-host links included).
    """

    def __init__(self, session_of, prefix: str, *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 views: ViewOptions = ViewOptions(cloud_max_rate_hz=10.0), log=None):
        import threading

        self.live = FoxgloveLive(host=host, port=port, views=views)
        self.prefix = prefix
        self._session_of = session_of
        self._bridge: ZenohFoxgloveBridge | None = None
        self._stop = threading.Event()
        self._log = log or (lambda text: None)
        self._thread = threading.Thread(target=self._attach, name="foxglove-attach", daemon=True)
        self._thread.start()

    def _attach(self) -> None:
        while not self._stop.is_set():
            session = self._session_of()
            if session is not None:
                self._bridge = ZenohFoxgloveBridge(session, self.live, [f"{self.prefix}/**"], self.prefix)
                self._log(f"Foxglove: serving {self.prefix}/** at {self.live.url}")
                return
            self._stop.wait(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        if self._bridge is not None:
            self._bridge.close()
        self.live.close()
