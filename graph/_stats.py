"""The supervisor's view of a run: per-node counters and latencies from the nodes' stats reports.

Each node instance (a process start, a restart) reports cumulative counters and
the latency samples since its previous report. Totals add up the instances, so
a restart neither loses nor double-counts anything.

Definitions (the summary JSON, CONTRACTS.md section 6):

- ``rate_hz``: messages per second on the node's busiest output, or for a node
  without outputs on its busiest input (first to last report).
- ``latency_ms_p50/p99``: age of the data when it leaves the node (send time -
  ``stamp``, the originating capture time), or for a sink when it takes it.
- ``drops``: messages an input lost in transit (sequence gaps) plus frames a
  ``latest`` input replaced before the node took them.
- ``end_to_end_ms``: the latency of the output named by ``[graph.report] end_to_end``
  (frame stamp -> robot command).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import numpy as np

_MAX_SAMPLES = 200_000


def _pct(samples, q: float) -> float | None:
    return float(np.percentile(np.asarray(samples, dtype=np.float64), q)) if len(samples) else None


class _Samples:
    """The last ``capacity`` samples (and, with ``timed``, their arrival times) in flat float64
    arrays that grow by half as they fill: 8 bytes a sample where a deque of Python floats
    took 32 (and of (t, v) tuples about 90), so half an hour of a 38 Hz node grows the
    supervisor by ~3 MB instead of ~15 MB that a soak reads as a leak."""

    def __init__(self, capacity: int = _MAX_SAMPLES, timed: bool = False):
        self.capacity = capacity
        self._v = np.empty(0, np.float64)
        self._t = np.empty(0, np.float64) if timed else None
        self._n = 0  # samples ever added; the last min(n, capacity) are kept

    def extend(self, values, now: float = 0.0) -> None:
        vals = np.asarray(values, dtype=np.float64).reshape(-1)[-self.capacity:]
        if not len(vals):
            return
        kept = len(self)
        if kept + len(vals) > len(self._v) and len(self._v) < self.capacity:
            size = min(self.capacity, max(4096, (3 * (kept + len(vals))) // 2))
            values, times = self.values(), self.times()
            self._v = np.concatenate([values, np.empty(size - kept)])
            if self._t is not None:
                self._t = np.concatenate([times, np.empty(size - kept)])
            self._n = kept
        cap = len(self._v)
        idx = (self._n + np.arange(len(vals))) % cap
        self._v[idx] = vals
        if self._t is not None:
            self._t[idx] = now
        self._n += len(vals)

    def __len__(self) -> int:
        return min(self._n, len(self._v))

    def _order(self) -> np.ndarray:
        cap = len(self._v)
        return np.arange(self._n - len(self), self._n) % cap if cap else np.zeros(0, int)

    def values(self) -> np.ndarray:
        """The kept samples, oldest first."""
        return self._v[self._order()]

    def times(self) -> np.ndarray:
        return self._t[self._order()] if self._t is not None else np.zeros(len(self))

    def since(self, t: float | None) -> np.ndarray:
        """The kept samples that arrived at ``t`` or later (all of them for None)."""
        return self.values() if t is None else self.values()[self.times() >= t]

    def __iter__(self):
        return iter(self.values().tolist())

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        return self.values() if dtype is None else self.values().astype(dtype)


class _NodeStats:
    def __init__(self, name: str):
        self.name = name
        self.instances: dict[str, dict] = {}
        self.latency = _Samples()
        self.out_age: dict[str, _Samples] = {}
        self.in_age: dict[str, _Samples] = {}
        self.hop = _Samples()
        self.series: list[tuple[float, int]] = []   # (t, total events)
        self.restarts = 0
        self.extra: dict[str, Any] = {}
        self.window = _Samples(timed=True)  # latency with arrival times, for the console's recent windows

    def total(self, what: str) -> dict[str, int]:
        """Per port: ``what`` summed over instances (outputs' "sent", inputs' counters)."""
        out: dict[str, int] = collections.Counter()
        for snap in self.instances.values():
            side = "outputs" if what == "sent" else "inputs"
            for port, st in snap.get(side, {}).items():
                out[port] += int(st.get(what, 0))
        return dict(out)

    def events(self) -> int:
        sent = self.total("sent")
        if sent:
            return max(sent.values())
        consumed = self.total("consumed")
        return max(consumed.values()) if consumed else 0

    def drops(self) -> int:
        gaps = sum(self.total("gaps").values())
        over = sum(self.total("overwritten").values())
        return gaps + over


class RunStats:
    def __init__(self, node_names: list[str], report: dict[str, str] | None = None):
        self._lock = threading.Lock()
        self.nodes = {n: _NodeStats(n) for n in node_names}
        self.report = dict(report or {})
        self.started = time.monotonic()
        # samples since the last take_window (the timeline's points)
        self._win_nodes: dict[str, list[float]] = {n: [] for n in node_names}
        self._win_e2e: list[float] = []
        self._win_restarts = 0
        e2e = self.report.get("end_to_end") or ""
        self._e2e_node, _, self._e2e_port = e2e.partition("/")

    def ingest(self, snap: dict) -> None:
        name = snap.get("node")
        with self._lock:
            st = self.nodes.get(name)
            if st is None:
                return
            st.instances[str(snap.get("instance"))] = snap
            now = time.monotonic()
            outs, ins = snap.get("outputs", {}), snap.get("inputs", {})
            for port, o in outs.items():
                st.out_age.setdefault(port, _Samples()).extend(o.get("age_ms", []))
            for port, i in ins.items():
                st.in_age.setdefault(port, _Samples()).extend(i.get("age_ms", []))
                st.hop.extend(i.get("hop_ms", []))
            lat = [v for o in outs.values() for v in o.get("age_ms", [])] if outs else \
                [v for i in ins.values() for v in i.get("age_ms", [])]
            st.latency.extend(lat)
            st.window.extend(lat, now)
            self._win_nodes[name].extend(lat)
            if name == self._e2e_node and self._e2e_port in outs:
                self._win_e2e.extend(outs[self._e2e_port].get("age_ms", []))
            st.series.append((now, st.events()))
            st.extra.update(snap.get("extra", {}))

    def restarted(self, names: list[str]) -> None:
        with self._lock:
            for n in names:
                if n in self.nodes:
                    self.nodes[n].restarts += 1
                    self._win_restarts += 1

    def take_window(self) -> dict[str, Any]:
        """Latency samples per node and end to end, and restarts, since the previous call."""
        with self._lock:
            out = {"nodes": self._win_nodes, "end_to_end": self._win_e2e, "restarts": self._win_restarts}
            self._win_nodes = {n: [] for n in self.nodes}
            self._win_e2e = []
            self._win_restarts = 0
        return out

    def _rate(self, st: _NodeStats, since: float | None = None) -> float | None:
        series = [p for p in st.series if since is None or p[0] >= since]
        if len(series) < 2 or series[-1][0] <= series[0][0]:
            return None
        return (series[-1][1] - series[0][1]) / (series[-1][0] - series[0][0])

    def table(self, window_s: float | None = None) -> str:
        """One line per node: rate, latency p50/p99, drops, restarts (over the last ``window_s``)."""
        with self._lock:
            since = None if window_s is None else time.monotonic() - window_s - 0.5
            rows = [("node", "rate Hz", "lat p50 ms", "lat p99 ms", "drops", "restarts")]
            for st in self.nodes.values():
                lat = st.window.since(since)
                rate = self._rate(st, since)
                rows.append((st.name, _fmt(rate, 1), _fmt(_pct(lat, 50), 2), _fmt(_pct(lat, 99), 2),
                             str(st.drops()), str(st.restarts)))
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        return "\n".join("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
                         for r in rows)

    def summary(self, duration_s: float) -> dict[str, Any]:
        with self._lock:
            nodes = {}
            for st in self.nodes.values():
                inputs = {}
                for port in sorted(set(self.total_ports(st))):
                    inputs[port] = {k: st.total(k).get(port, 0) for k in ("received", "consumed", "gaps",
                                                                         "overwritten", "malformed", "stale_events")}
                nodes[st.name] = {
                    "rate_hz": self._rate(st),
                    "latency_ms_p50": _pct(st.latency, 50),
                    "latency_ms_p99": _pct(st.latency, 99),
                    "drops": st.drops(),
                    "restarts": st.restarts,
                    "messages": st.events(),
                    "hop_ms_p50": _pct(st.hop, 50),
                    "hop_ms_p99": _pct(st.hop, 99),
                    "malformed": sum(st.total("malformed").values()),
                    "inputs": inputs,
                    "sent": st.total("sent"),
                    **({"extra": st.extra} if st.extra else {}),
                }
            e2e = self._port_samples(self.report.get("end_to_end"))
            tracking = None
            tref = self.report.get("tracking")
            for st in self.nodes.values():
                if (tref is None or st.name == tref.split("/")[0]) and isinstance(st.extra.get("tracking"), dict):
                    tracking = st.extra["tracking"]
                    break
            return {
                "duration_s": duration_s,
                "nodes": nodes,
                "end_to_end_ms_p50": _pct(e2e, 50),
                "end_to_end_ms_p99": _pct(e2e, 99),
                "seams": self._port_count(self.report.get("seams")),
                "commands": self._port_count(self.report.get("commands")),
                "tracking": tracking if tracking is not None else {"rms_mm": None, "max_mm": None, "speed_mm_s": None},
            }

    @staticmethod
    def total_ports(st: _NodeStats) -> list[str]:
        return [p for snap in st.instances.values() for p in snap.get("inputs", {})]

    def _port_samples(self, ref: str | None) -> list[float]:
        if not ref:
            return []
        node, _, port = ref.partition("/")
        st = self.nodes.get(node)
        return list(st.out_age[port]) if st and port in st.out_age else []

    def _port_count(self, ref: str | None) -> int | None:
        if not ref:
            return None
        node, _, port = ref.partition("/")
        st = self.nodes.get(node)
        return st.total("sent").get(port, 0) if st else None


def _fmt(v: float | None, digits: int) -> str:
    return "-" if v is None else f"{v:.{digits}f}"
