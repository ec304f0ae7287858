"""The seam node on a real Zenoh session: frames in, seam results out, and its parameters checked."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.graph.message import frame_to_message
from weldseam.graph.testing import NodeHarness
from weldseam.nodes.seam import SeamNode


def test_a_stream_of_one_scene_gives_the_same_seam_frame_after_frame():
    from weldseam.sim import render_scene

    frame = render_scene("paper_curved", seed=3).frame
    with NodeHarness(SeamNode) as h:
        results = []
        for seq in range(3):
            frame.seq = seq
            h.send("frame", frame_to_message(frame))
            results.append(h.recv("seam", timeout=120.0))
    assert [r.meta["status"] for r in results] == ["ok", "ok", "ok"]
    # The later frames reuse the first frame's table plane (the node tracks it); the seam
    # must not move for it.
    for r in results[1:]:
        np.testing.assert_allclose(r.arrays["path"], results[0].arrays["path"], atol=1e-5)


@pytest.mark.parametrize("params, what", [({"track_table": "yes"}, "track_table"), ({"device": "tpu"}, "device")])
def test_bad_parameters_are_fatal_when_the_graph_is_loaded(params, what):
    from weldseam.graph import FatalNodeError

    with pytest.raises(FatalNodeError, match=what):
        SeamNode.check_params(params)
