"""The robot graph node on the in-memory bus with the real-time simulated controller."""

from __future__ import annotations

import time

import numpy as np
import pytest

from weldseam.graph import FatalNodeError, Message
from weldseam.graph.testing import NodeHarness
from weldseam.nodes import BUILTIN_NODES
from weldseam.nodes.robot import RobotNode

# a 20 mm seam right below the simulated arm's start pose, so the approach is short
SEAM = np.stack([np.linspace(0.50, 0.52, 21), np.zeros(21), np.full(21, 0.10)], axis=1)


def _seam_msg(frame_id="robot_base", stamp=None):
    return Message("weldseam/seam", stamp=stamp or time.time_ns(), frame_id=frame_id,
                   arrays={"path": SEAM}, meta={"status": "ok"})


def _wait_state(h, cond, timeout=30.0):
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        try:
            last = h.recv("state", timeout=1.0)
        except TimeoutError:
            continue
        if cond(last):
            return last
    raise AssertionError(f"state never satisfied the condition; last: {last and last.meta}")


def test_registered_as_builtin():
    assert BUILTIN_NODES["robot"] == "weldseam.nodes.robot:RobotNode"


def test_node_traces_a_seam_and_reports_commands_with_the_frame_stamp():
    params = {"speed": 0.02, "approach": 0.02, "retreat": 0.02, "rapid_speed": 0.1, "approach_speed": 0.05}
    with NodeHarness(RobotNode, name="robot", params=params) as h:
        stamp = time.time_ns()
        h.send("seam_robot", _seam_msg(stamp=stamp))
        cmd = h.recv("command_out", timeout=10)
        assert cmd.stamp == stamp and cmd.meta["kind"] == "plan"
        assert cmd.meta["handover_ns"] >= stamp and cmd.arrays["targets"].shape[1] == 3
        traced = _wait_state(h, lambda m: m.meta["phase"] == "trace")
        assert np.linalg.norm(traced.arrays["position"][:2] - SEAM[0, :2]) < 0.025
        done = _wait_state(h, lambda m: m.meta["traces_done"] == 1)
        assert done.meta["fault"] is None and done.meta["progress"] == 1.0
        # ended above the seam end after the retreat
        np.testing.assert_allclose(done.arrays["position"], SEAM[-1] + [0, 0, 0.02], atol=1e-4)


def test_stop_command_and_uncalibrated_seams():
    with NodeHarness(RobotNode, name="robot", params={"speed": 0.01}) as h:
        for _ in range(3):
            h.send("seam_robot", _seam_msg(frame_id="camera"))
        st = _wait_state(h, lambda m: m.meta["seams_refused"] == 3)
        assert st.meta["phase"] == "idle" and not st.meta["moving"]
        h.send("seam_robot", _seam_msg())
        _wait_state(h, lambda m: m.meta["phase"] in ("approach", "descend", "trace"))
        h.send("command", Message("weldseam/command", meta={"command": "stop"}))
        st = _wait_state(h, lambda m: m.meta["phase"] == "stopped" and not m.meta["moving"])
        assert st.meta["fault"] == "stop commanded"
        h.send("command", Message("weldseam/command", meta={"command": "resume"}))
        st = _wait_state(h, lambda m: m.meta["phase"] == "idle")
        assert st.meta["fault"] is None


def test_bad_parameters_are_fatal():
    with pytest.raises(FatalNodeError, match="unknown robot parameter"):
        RobotNode(sped=0.01)
    with pytest.raises(FatalNodeError, match="mode"):
        RobotNode(mode="weave")


def test_seam_below_min_confidence_is_not_welded_and_the_state_says_so():
    params = {"speed": 0.02, "approach": 0.02, "retreat": 0.02, "rapid_speed": 0.1, "approach_speed": 0.05,
              "min_confidence": 0.6}
    with NodeHarness(RobotNode, name="robot", params=params) as h:
        unsure = _seam_msg()
        unsure.meta["confidence"] = 0.35
        h.send("seam_robot", unsure)
        st = _wait_state(h, lambda m: m.meta["low_confidence"] == 1)
        assert st.meta["phase"] == "idle" and not st.meta["moving"] and st.meta["seams_used"] == 0
        assert "0.35" in st.meta["refusal"] and "0.60" in st.meta["refusal"]
        with pytest.raises(TimeoutError):
            h.recv("command_out", timeout=0.5)
        sure = _seam_msg()
        sure.meta["confidence"] = 0.9
        h.send("seam_robot", sure)
        _wait_state(h, lambda m: m.meta["phase"] in ("approach", "descend", "trace"))
    with pytest.raises(FatalNodeError, match="min_confidence"):
        RobotNode(min_confidence=1.5)
