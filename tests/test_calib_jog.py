"""Collecting with a real cell's workflow: the operator jogs, the camera node's frames arrive over Zenoh."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

from weldseam.calib import HexagonTarget, PosePlan
from weldseam.apps.calib import ZenohFrames
from weldseam.calib import collect_jog
from weldseam.calib._sim import Plate, SimCamera

from graph_support import free_port


@pytest.fixture(scope="module")
def camera():
    from weldseam.sim import look_at

    return SimCamera(look_at(np.array([0.45, -0.30, 1.10]), np.array([0.45, 0.05, 0.20])), seed=8)


def test_jogged_poses_are_recorded_with_the_measured_tcp(camera):
    from weldseam.robot import open_controller

    controller = open_controller("sim:virtual", repeatability_m=5e-5, seed=3)
    prompts = []

    def operator(prompt: str) -> str:
        """Jog where the prompt says (the pendant), except skip the second suggestion."""
        prompts.append(prompt)
        if len(prompts) == 2:
            return "s"
        x, y, z = (int(v) / 1e3 for v in re.search(r"X=(-?\d+) Y=(-?\d+) Z=(-?\d+)", prompt).groups())
        p = np.array([x, y, z])
        face = camera.camera_to_world[:3, 3] - p
        controller.move_to(p, -face / np.linalg.norm(face), speed=0.2)
        controller.wait_idle(timeout=60)
        return ""

    def grab():
        s = controller.state()
        d = np.asarray(s.tool_dir)
        x = np.cross(d, [0.0, 0.0, 1.0])
        return camera.render([Plate(np.asarray(s.position), -d, x / np.linalg.norm(x), HexagonTarget())])

    lines = []
    data = collect_jog(4, controller, grab, plan=PosePlan(max_tilt_deg=0.0), seed=2, ask=operator,
                       say=lines.append)
    assert data.source == "jog" and len(data) == 4 and len(prompts) >= 5
    assert any("4/4" in line for line in lines)
    # what was recorded is where the camera saw the plate, in the robot frame (within the sensor's bias)
    T = camera.camera_to_world
    seen = data.camera_xyz @ T[:3, :3].T + T[:3, 3]
    assert np.linalg.norm(seen - data.robot_xyz, axis=1).max() < 0.012


def test_frames_come_from_the_camera_node_over_zenoh(camera):
    from weldseam.graph._graphfile import ZenohSettings
    from weldseam.graph._zenoh import open_session
    from weldseam.graph.message import encode, frame_to_message

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    pub_session = open_session(ZenohSettings(mode="peer", shm=False), listen=[endpoint])
    key = f"wstest/calib-{port}/camera/frame"
    frame = camera.render([])
    payload = encode(frame_to_message(frame))
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            pub_session.put(key, payload)
            time.sleep(0.05)

    frames = ZenohFrames(key, (endpoint,))
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        got = frames.next_frame(timeout=10.0)
        assert got.points.shape == frame.points.shape and got.intrinsics == frame.intrinsics
        np.testing.assert_array_equal(got.points, frame.points)
    finally:
        stop.set()
        thread.join(2)
        frames.close()
        pub_session.close()
