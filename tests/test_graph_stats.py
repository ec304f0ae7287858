"""The supervisor's sample store: the last samples of a run, in order, bounded, and small."""

from __future__ import annotations

import collections
import tracemalloc

import numpy as np
import pytest

from weldseam.graph._stats import RunStats, _Samples


@pytest.mark.parametrize("capacity", [1, 100, 5000])
def test_keeps_the_last_samples_in_arrival_order_like_a_bounded_deque(capacity):
    store = _Samples(capacity=capacity, timed=True)
    oracle: collections.deque = collections.deque(maxlen=capacity)
    rng = np.random.default_rng(capacity)
    for t in range(300):
        batch = rng.random(int(rng.integers(0, 60)))
        store.extend(batch, now=float(t))
        oracle.extend((float(t), v) for v in batch)
    assert store.values().tolist() == [v for _, v in oracle]
    assert store.since(250.0).tolist() == [v for t, v in oracle if t >= 250.0]


def test_a_long_run_of_reports_grows_the_supervisor_by_its_samples_only():
    stats = RunStats(["robot"], report={"end_to_end": "robot/command_out"})

    def report(k: int) -> dict:
        ages = list(np.full(76, 1.5))  # 38 Hz reported every 2 s
        return {"node": "robot", "instance": "1", "outputs": {"command_out": {"sent": 76 * k, "age_ms": ages}},
                "inputs": {"seam": {"received": 76 * k, "consumed": 76 * k, "age_ms": ages, "hop_ms": ages}}}

    for k in range(50):
        stats.ingest(report(k))
        stats.take_window()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for k in range(50, 950):  # half an hour of reports; the supervisor's timeline takes a window each
        stats.ingest(report(k))
        stats.take_window()
    grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(before, "filename"))
    tracemalloc.stop()
    # 68 400 samples in each of five stores: 8 bytes a sample (16 with a time) is ~3.3 MB;
    # the deques of Python floats and (t, v) tuples this replaced held ~15 MB.
    assert grown < 5e6, grown
    assert stats.summary(1800.0)["end_to_end_ms_p50"] == pytest.approx(1.5)
