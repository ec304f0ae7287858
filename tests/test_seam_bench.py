"""The frame probe behind ``weldseam bench --stage extract`` counts what a frame costs."""

from __future__ import annotations

import numpy as np

from weldseam.kernels.device import warp
from weldseam.seam.bench import FrameProbe


def test_probe_counts_launches_readbacks_and_allocations_and_then_lets_go():
    wp = warp()

    @wp.kernel
    def _double(a: wp.array(dtype=float)):
        i = wp.tid()
        a[i] = 2.0 * a[i]

    with FrameProbe("cpu") as probe:
        a = wp.array(np.ones(8, np.float32), dtype=float, device="cpu")   # an allocation
        wp.launch(_double, dim=8, inputs=[a], device="cpu")
        wp.launch(_double, dim=8, inputs=[a], device="cpu")
        out = a.numpy()                                                   # a readback
        wp.utils.array_scan(a, wp.empty_like(a), inclusive=True)          # a launch and an allocation
    assert (out == 4.0).all()
    assert probe.counts.launches == 3
    assert probe.counts.host_syncs == 1
    assert probe.counts.allocations == 2
    # Outside the context nothing is counted any more.
    wp.launch(_double, dim=8, inputs=[a], device="cpu")
    a.numpy()
    assert (probe.counts.launches, probe.counts.host_syncs, probe.counts.allocations) == (3, 1, 2)


def test_a_cold_extractor_allocates_and_a_warm_one_does_not():
    from weldseam.seam import SeamExtractor
    from weldseam.sim import render_scene

    frame = render_scene("plates_straight", seed=2).frame
    extractor = SeamExtractor(device="cpu")
    with FrameProbe("cpu") as cold:
        extractor(frame)
    extractor(frame)
    with FrameProbe("cpu") as warm:
        result = extractor(frame)
    assert result.ok
    assert cold.counts.allocations > 0
    assert warm.counts.allocations == 0
