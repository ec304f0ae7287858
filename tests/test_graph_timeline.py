"""The run summary's timeline and drift figures (what `weldseam run --json` reports for a soak)."""

from __future__ import annotations

import numpy as np

from weldseam.graph._timeline import Timeline


def test_drift_compares_the_first_and_the_last_five_minutes_after_warm_up_in_bounded_memory():
    tl = Timeline(10.0, duration_s=1800.0)
    rng = np.random.default_rng(0)
    for i in range(1, 181):
        t = 10.0 * i
        e2e = [] if t < 60 else list(rng.uniform(100.0, 200.0, 40) * (1.2 if t > 1500 else 1.0))
        tl.sample(t, {"camera": 300.0, "seam": 400.0 if t < 1000 else 440.0, "gone": None},
                  {"end_to_end": e2e, "nodes": {"seam": [50.0] * 10}, "restarts": 0})
    d = tl.drift(1800.0)
    assert d["warm_at_s"] == 60.0 and d["window_s"] == 300.0
    assert d["first"]["from_s"] == 60.0 and d["last"]["to_s"] == 1800.0
    assert d["first"]["rss_mb_median"] == 700.0 and d["last"]["rss_mb_median"] == 740.0
    assert abs(d["rss_drift_pct"] - 40 / 700 * 100) < 0.01
    assert d["rss_mb_by_process"]["seam"]["drift_pct"] == 10.0 and d["rss_mb_by_process"]["camera"]["drift_pct"] == 0
    # uniform 100..200 ms: p99 near 199 ms, then 20 % slower in the last window
    assert 195 < d["first"]["end_to_end_ms_p99"] < 200 and 234 < d["last"]["end_to_end_ms_p99"] < 240
    assert 15 < d["end_to_end_p99_drift_pct"] < 25
    assert d["nodes"]["seam"]["p99_drift_pct"] == 0
    assert len(tl.points) == 180 and tl.points[-1]["rss_mb"] == {"camera": 300.0, "seam": 440.0}
    # the raw samples kept: the first window and the latest one, not the whole run
    kept = sum(len(v) for v in tl._first.values()) + sum(len(v) for v in tl._last.values())
    assert kept < 2 * 32 * 50 + 200


def test_a_short_run_says_it_has_no_drift_figure():
    tl = Timeline(10.0, duration_s=15.0)
    tl.sample(10.0, {"a": 1.0}, {"end_to_end": [1.0], "nodes": {}, "restarts": 0})
    assert "note" in tl.drift(15.0)
