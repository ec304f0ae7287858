"""Zenoh under the graph: session configuration, QoS mapping, shared-memory publishing.

QoS on the wire (see ``_qos``):

========== =================== ================== ================= ===================
port QoS   congestion control  priority           subscriber side   slow consumer
========== =================== ================== ================= ===================
latest     DROP                DATA               one-slot mailbox  sees the newest
reliable   BLOCK               INTERACTIVE_HIGH   FIFO (1024)       publisher waits
========== =================== ================== ================= ===================

Both are declared ``Reliability.RELIABLE`` and ``express`` (no batching delay).
Separate priorities mean a 12 MB cloud never delays a robot command queued behind it.

Shared memory: with ``shm = true`` the session enables Zenoh's shared-memory
transport and each process owns a :class:`zenoh.shm.ShmProvider` pool; messages of
``SHM_THRESHOLD`` bytes or more are encoded and written into a pool buffer and
published as SHM, so a subscriber in another process of the same host maps the
buffer instead of receiving it over a socket. Subscribers on other hosts get the
same bytes over the network (Zenoh copies an SHM buffer out when the link is not
local). zenoh-python (1.x) exposes no buffer protocol on ``ZShmMut``/``ZBytes``:
the publisher writes into SHM with one copy and the subscriber reads with one
copy (``to_bytes``), which the per-hop latency figures include.
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

from weldseam.errors import InputError
from weldseam.graph._bus import Deliver
from weldseam.graph._graphfile import ZenohSettings
from weldseam.graph._node import make_attachment
from weldseam.graph._qos import LATEST
from weldseam.graph.message import Message, _layout, encode_into, loaned_bytes

#: Messages at least this large go through the shared-memory pool (smaller ones are cheaper inline).
SHM_THRESHOLD = 64 * 1024


def build_config(settings: ZenohSettings, *, listen: list[str] | None = None):
    """A ``zenoh.Config`` for ``settings`` (base file, then our keys on top)."""
    import zenoh

    try:
        config = zenoh.Config.from_file(settings.config) if settings.config else zenoh.Config()
    except Exception as exc:
        raise InputError(f"bad Zenoh config ({_zerr(exc)})", settings.config) from None
    if settings.config:
        from weldseam.graph.router import resolve_config_paths

        resolve_config_paths(config, os.path.dirname(settings.config))

    def put(path: str, value: Any) -> None:
        try:
            config.insert_json5(path, json.dumps(value))
        except Exception as exc:
            raise InputError(f"zenoh setting {path} = {value!r} rejected ({_zerr(exc)})") from None

    put("mode", settings.mode)
    if settings.connect:
        put("connect/endpoints", list(settings.connect))
    endpoints = list(listen if listen is not None else settings.listen)
    if endpoints:
        put("listen/endpoints", endpoints)
    elif settings.mode == "client":
        pass
    elif settings.mode == "peer" and not settings.config:
        # A peer that nobody dials needs no listening socket (and should not open one on every interface).
        put("listen/endpoints", [])
    put("scouting/multicast/enabled", bool(settings.multicast_scouting))
    put("transport/shared_memory/enabled", bool(settings.shm))
    if settings.lease_ms:
        put("transport/link/tx/lease", int(settings.lease_ms))
        put("transport/link/tx/keep_alive", 4)
    # Reconnect quickly after a cut link or a restarted router.
    put("connect/retry", {"period_init_ms": 200, "period_max_ms": 2000, "period_increase_factor": 2})
    if settings.mode in ("client", "peer") and settings.connect:
        put("connect/timeout_ms", 10000 if settings.mode == "client" else 0)
        put("connect/exit_on_failure", False)
    if settings.user:
        put("transport/auth/usrpwd/user", settings.user)
        put("transport/auth/usrpwd/password", _password(settings))
    if settings.dictionary_file:
        put("transport/auth/usrpwd/dictionary_file", settings.dictionary_file)
    if settings.root_ca:
        put("transport/link/tls/root_ca_certificate", settings.root_ca)
    if settings.cert:
        put("transport/link/tls/listen_certificate", settings.cert)
        put("transport/link/tls/listen_private_key", settings.key)
        put("transport/link/tls/connect_certificate", settings.cert)
        put("transport/link/tls/connect_private_key", settings.key)
    if settings.mtls:
        put("transport/link/tls/enable_mtls", True)
    if settings.acl:
        try:
            acl = zenoh.Config.from_file(settings.acl).get_json("access_control")
        except Exception as exc:
            raise InputError(f"bad ACL file ({_zerr(exc)})", settings.acl) from None
        put("access_control", json.loads(acl))
    for path, value in settings.insert.items():
        put(path, value)
    return config


def _password(settings: ZenohSettings) -> str:
    env = os.environ.get("WELDSEAM_ZENOH_PASSWORD")
    if env:
        return env
    if settings.password_file:
        return Path(settings.password_file).read_text(encoding="utf-8").strip()
    if settings.password is not None:
        return settings.password
    raise InputError(f"zenoh user {settings.user!r} has no password (password_file, password or "
                     f"$WELDSEAM_ZENOH_PASSWORD)")


def _zerr(exc: BaseException) -> str:
    return str(exc).split(" at /")[0].strip()


def open_session(settings: ZenohSettings, *, listen: list[str] | None = None):
    import zenoh

    config = build_config(settings, listen=listen)
    try:
        return zenoh.open(config)
    except Exception as exc:
        raise InputError(f"cannot open a Zenoh session ({_zerr(exc)})") from None


def _prefault(provider, pool_bytes: int, chunk: int = 1 << 20) -> None:
    """Touch every page of a new SHM pool once.

    The allocator walks through the whole pool before it reuses freed chunks, so
    without this every frame of the first pass (a 64 MB pool holds 70 depth frames)
    pays a page fault per 4 KiB page on the publisher's side: ~0.3 ms per 0.87 MB.
    """
    import zenoh.shm

    zeros = bytes(chunk)
    held = []
    try:
        while len(held) * chunk < pool_bytes:
            buf = provider.alloc(chunk, zenoh.shm.JustAlloc())
            buf[0:chunk] = zeros
            held.append(buf)
    except Exception:
        pass  # pool exhausted: every page touched
    del held
    try:
        provider.garbage_collect()
    except Exception:
        pass


def undeclare_all(handles: Any) -> None:
    """Undeclare every Zenoh subscriber, publisher or liveliness token of ``handles``,
    each best effort: at shutdown the session may already be closing, and one that
    fails must not leave the others declared."""
    for handle in handles:
        try:
            handle.undeclare()
        except Exception:
            pass


class ZenohBus:
    """The graph's :class:`~weldseam.graph._bus.Bus` over one Zenoh session."""

    def __init__(self, session, *, shm: bool = True, shm_pool_bytes: int = 64 << 20, owns_session: bool = True):
        self.session = session
        self._owns = owns_session
        self._provider = None
        self._provider_lock = threading.Lock()
        self._shm = shm
        self._pool_bytes = int(shm_pool_bytes)
        self.shm_fallbacks = 0

    @classmethod
    def open(cls, settings: ZenohSettings, **kw) -> "ZenohBus":
        return cls(open_session(settings, **kw), shm=settings.shm,
                   shm_pool_bytes=int(settings.shm_pool_mb * (1 << 20)))

    def provider(self):
        if not self._shm:
            return None
        with self._provider_lock:
            if self._provider is None:
                import zenoh.shm

                self._provider = zenoh.shm.ShmProvider.default_backend(self._pool_bytes)
                _prefault(self._provider, self._pool_bytes)
            return self._provider

    def publisher(self, key: str, qos: str, source: str) -> "ZenohPublisher":
        import zenoh

        latest = qos == LATEST
        pub = self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.DROP if latest else zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.DATA if latest else zenoh.Priority.INTERACTIVE_HIGH,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )
        return ZenohPublisher(self, pub, source.encode())

    def subscribe(self, key: str, qos: str, deliver: Deliver):
        def on_sample(sample) -> None:
            deliver(sample.payload, sample.attachment)

        return _ZenohSubscription(self.session.declare_subscriber(key, on_sample))

    def put_raw(self, key: str, data: bytes) -> None:
        self.session.put(key, data)

    def close(self) -> None:
        if self._owns:
            try:
                self.session.close()
            except Exception:
                pass


class _ZenohSubscription:
    def __init__(self, sub):
        self._sub = sub

    def close(self) -> None:
        undeclare_all([self._sub])


class ZenohPublisher:
    def __init__(self, bus: ZenohBus, pub, source: bytes):
        self._bus = bus
        self._pub = pub
        self._source = source
        self._scratch: bytearray | None = None

    def put(self, msg: Message) -> None:
        import time

        buf = loaned_bytes(msg)
        if buf is None:
            layout = _layout(msg)
            size = 8 + len(layout[0]) + layout[1]
            buf = self._scratch
            if buf is None or len(buf) != size:
                # One encode buffer per publisher, reused while the size stays (frames stream):
                # both ways out copy it (into SHM, or into the ZBytes), so reuse is safe.
                buf = self._scratch = bytearray(size)
            encode_into(msg, buf, _layout_cache=layout)
        size = len(buf)
        payload: Any = None
        provider = self._bus.provider() if size >= SHM_THRESHOLD else None
        if provider is not None:
            payload = self._shm_payload(provider, buf)
        if payload is None:
            payload = buf
        self._pub.put(payload, attachment=make_attachment(self._source, time.time_ns()))

    def _shm_payload(self, provider, buf: bytearray):
        import zenoh.shm

        try:
            shm = provider.alloc(len(buf), zenoh.shm.GarbageCollect())  # try, collect freed chunks, retry
        except Exception:
            self._bus.shm_fallbacks += 1  # pool full (slow subscribers hold buffers): send inline
            return None
        shm[0:len(buf)] = buf  # zenoh-python's ZShmMut takes bytes/bytearray only (no buffer protocol)
        return shm

    def put_raw(self, data: bytes) -> None:
        self._pub.put(bytes(data))

    def matched(self) -> bool:
        try:
            return bool(self._pub.matching_status.matching)
        except Exception:
            return True

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:
            pass
