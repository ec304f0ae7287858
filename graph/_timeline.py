"""A run over time: resident memory and latency per period, and their drift (the soak figures).

The supervisor calls :meth:`Timeline.sample` every ``period_s`` with the resident memory of
its processes; the latencies come from :class:`RunStats` (the samples ingested since the
previous point). :meth:`Timeline.report` adds to the run summary:

- ``timeline``: one point per period, ``{"t_s", "rss_mb" {process: MB}, "rss_mb_total",
  "end_to_end_ms_p50", "end_to_end_ms_p99", "end_to_end_n", "nodes" {node: {"latency_ms_p50",
  "latency_ms_p99", "n"}}, "restarts"}``.
- ``drift``: the first and the last window of ``window_s`` (300 s for runs of 15 min or more,
  else a third of the run). The first window starts at the first end-to-end sample (the
  cell is warm: every process imported, kernels compiled, the robot commanding), not at 0,
  so start-up is not counted as drift. Memory: the median of the cell's total resident
  memory over the window's points; latency: p50 / p99 of every end-to-end sample in the
  window. ``*_drift_pct`` = (last - first) / first x 100. The same per node (``nodes``: its
  latency p50 / p99) and per process (``rss_mb_by_process``).
- ``lost_reliable``: sequence gaps (a message that never arrived while its publisher kept
  running) on every reliable input fed only by reliable publishers, per input; a reliable
  input fed by a ``latest`` publisher (the robot's state) is listed apart (``not_promised``).
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any

import numpy as np

_PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20 if hasattr(os, "sysconf") else 4096 / 2**20


def rss_mb(pid: int) -> float | None:
    """Resident memory of a process, MB (None when it is gone)."""
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * _PAGE_MB
    except (OSError, ValueError, IndexError):
        return None


def _pct(values, q: float) -> float | None:
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if len(values) else None


def _round(v: float | None, digits: int = 2) -> float | None:
    return None if v is None else round(float(v), digits)


class Timeline:
    """``window_s``: the drift windows' length, s (None: 300 s, or a third of ``duration_s``
    after warm-up when the run is shorter than 15 min). Memory stays bounded however long the
    run: the points (a few hundred bytes each) and the raw latency samples of the first and of
    the latest window only."""

    def __init__(self, period_s: float = 10.0, duration_s: float | None = None, window_s: float | None = None,
                 end_to_end: bool = True):
        """``end_to_end``: the graph reports an end-to-end latency (warm = its first sample)."""
        self.period_s = float(period_s)
        self.end_to_end = end_to_end
        self.duration_s = duration_s
        self.window_s = window_s
        self.points: list[dict[str, Any]] = []
        self._warm: float | None = None
        # raw latency samples (t_s, ms) per series ("end_to_end" and one per node)
        self._first: dict[str, list[tuple[float, float]]] = {}
        self._last: dict[str, deque[tuple[float, float]]] = {}
        self._next = self.period_s

    def _window(self, warm: float) -> float:
        if self.window_s is not None:
            return self.window_s
        if self.duration_s is None or self.duration_s - warm >= 900.0:
            return 300.0
        return max(self.period_s, (self.duration_s - warm) / 3.0)

    def due(self, t_s: float) -> bool:
        return t_s >= self._next

    def _keep(self, series: str, t_s: float, values: list[float]) -> None:
        if not values:
            return
        window = self._window(self._warm if self._warm is not None else t_s)
        if self._warm is not None and t_s <= self._warm + window:
            self._first.setdefault(series, []).extend((t_s, v) for v in values)
        last = self._last.setdefault(series, deque())
        last.extend((t_s, v) for v in values)
        while last and last[0][0] < t_s - window - self.period_s:
            last.popleft()

    def sample(self, t_s: float, rss: dict[str, float | None], window: dict[str, Any]) -> None:
        """One point at ``t_s`` (s since start): ``rss`` per process, ``window`` from RunStats.take_window."""
        self._next = t_s + self.period_s
        e2e = window.get("end_to_end", [])
        if self._warm is None and (e2e or not self.end_to_end):
            self._warm = t_s
        live = {k: round(v, 1) for k, v in rss.items() if v is not None}
        self.points.append({
            "t_s": round(t_s, 2), "rss_mb": live, "rss_mb_total": round(sum(live.values()), 1),
            "end_to_end_ms_p50": _round(_pct(e2e, 50)), "end_to_end_ms_p99": _round(_pct(e2e, 99)),
            "end_to_end_n": len(e2e),
            "nodes": {n: {"latency_ms_p50": _round(_pct(v, 50)), "latency_ms_p99": _round(_pct(v, 99)), "n": len(v)}
                      for n, v in window.get("nodes", {}).items()},
            "restarts": window.get("restarts", 0)})
        self._keep("end_to_end", t_s, e2e)
        for n, v in window.get("nodes", {}).items():
            self._keep(n, t_s, v)

    def drift(self, duration_s: float) -> dict[str, Any]:
        warm = self._warm if self._warm is not None else (self.points[0]["t_s"] if self.points else 0.0)
        window = self._window(warm)
        out: dict[str, Any] = {"window_s": round(window, 1), "warm_at_s": round(warm, 1)}
        if len(self.points) < 2 or duration_s - window < warm:
            out["note"] = "run too short for a drift figure"
            return out
        spans = {"first": (warm, warm + window), "last": (duration_s - window, duration_s + self.period_s)}

        def raw(name: str, series: str) -> list[float]:
            lo, hi = spans[name]
            src = self._first.get(series, []) if name == "first" else self._last.get(series, ())
            return [v for t, v in src if lo <= t <= hi]

        def change(a, b):
            return None if a is None or b is None or a == 0 else round((b - a) / a * 100.0, 2)

        for name, (lo, hi) in spans.items():
            pts = [p["rss_mb_total"] for p in self.points if lo <= p["t_s"] <= hi and p["rss_mb_total"] > 0]
            lat = raw(name, "end_to_end")
            out[name] = {"from_s": round(lo, 1), "to_s": round(min(hi, duration_s), 1),
                         "rss_mb_median": _round(_median(pts), 1),
                         "end_to_end_ms_p50": _round(_pct(lat, 50)), "end_to_end_ms_p99": _round(_pct(lat, 99)),
                         "end_to_end_n": len(lat)}
        out["rss_drift_pct"] = change(out["first"]["rss_mb_median"], out["last"]["rss_mb_median"])
        out["end_to_end_p50_drift_pct"] = change(out["first"]["end_to_end_ms_p50"], out["last"]["end_to_end_ms_p50"])
        out["end_to_end_p99_drift_pct"] = change(out["first"]["end_to_end_ms_p99"], out["last"]["end_to_end_ms_p99"])
        nodes = {}
        for n in sorted(set(self._first) | set(self._last)):
            if n == "end_to_end":
                continue
            row = {}
            for name in spans:
                lat = raw(name, n)
                row[f"{name}_p50"], row[f"{name}_p99"] = _round(_pct(lat, 50)), _round(_pct(lat, 99))
            row["p50_drift_pct"] = change(row["first_p50"], row["last_p50"])
            row["p99_drift_pct"] = change(row["first_p99"], row["last_p99"])
            nodes[n] = row
        out["nodes"] = nodes
        rss_first = [p["rss_mb"] for p in self.points if spans["first"][0] <= p["t_s"] <= spans["first"][1]]
        rss_last = [p["rss_mb"] for p in self.points if spans["last"][0] <= p["t_s"] <= spans["last"][1]]
        procs = sorted({k for p in rss_first + rss_last for k in p})
        out["rss_mb_by_process"] = {
            k: {"first": _round(_median([p[k] for p in rss_first if k in p]), 1),
                "last": _round(_median([p[k] for p in rss_last if k in p]), 1)} for k in procs}
        for k, v in out["rss_mb_by_process"].items():
            v["drift_pct"] = change(v["first"], v["last"])
        return out


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def lost_reliable(summary_nodes: dict[str, Any], graph) -> dict[str, Any]:
    """Sequence gaps on the reliable links: a reliable input whose every publisher in the graph
    is reliable too (``total``; the design promises these), and apart from them reliable inputs
    fed by a ``latest`` publisher, which drops rather than waits by design (``not_promised``)."""
    from weldseam.graph._bus import key_matches
    from weldseam.graph._qos import RELIABLE

    promised: dict[str, int] = {}
    other: dict[str, int] = {}
    for name, node in summary_nodes.items():
        spec = graph.nodes.get(name)
        if spec is None:
            continue
        for port, counts in node.get("inputs", {}).items():
            inp = spec.inputs.get(port)
            if inp is None or inp.qos != RELIABLE:
                continue
            pubs = [o.qos for n in graph.nodes.values() if n.name != name for o in n.outputs.values()
                    if key_matches(inp.key, o.key) or key_matches(o.key, inp.key)]
            (promised if all(q == RELIABLE for q in pubs) else other)[f"{name}/{port}"] = int(counts.get("gaps", 0))
    return {"total": sum(promised.values()), "inputs": promised,
            "not_promised": {"total": sum(other.values()), "inputs": other}}
