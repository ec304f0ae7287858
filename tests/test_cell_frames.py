"""The simulated cell's frames and its bundled calibration agree with each other (no rendering)."""

from __future__ import annotations

import json

import numpy as np

from helpers import run_cli
from weldseam.apps.run import DEFAULT_GRAPH
from weldseam.robot import sim_cell

CELLS = DEFAULT_GRAPH.parent


def test_camera_pose_is_the_one_the_bundled_calibration_was_collected_with():
    data = json.loads((CELLS / "sim_calibration_data.json").read_text())
    collected = np.asarray(data["meta"]["camera_to_robot"])
    truth = sim_cell.world_to_robot_base() @ sim_cell.camera_to_world()
    np.testing.assert_allclose(truth, collected, atol=1e-9)
    np.testing.assert_allclose(sim_cell.camera_to_robot(), collected, atol=1e-9)
    np.testing.assert_allclose(sim_cell.world_to_robot_base() @ sim_cell.robot_base_to_world(), np.eye(4))


def test_the_calibration_cell_defaults_are_the_cell_mount():
    from weldseam.calib import SimCell

    fields = SimCell.__dataclass_fields__
    assert tuple(fields["camera_position"].default) == sim_cell.CAMERA_POSITION_ROBOT
    assert tuple(fields["camera_look_at"].default) == sim_cell.CAMERA_LOOK_AT_ROBOT


def test_bundled_model_is_fit_to_the_bundled_data_and_maps_the_seam_region_within_a_millimetre():
    from weldseam.calib import load_model, read_data
    from weldseam.sim import CAMERAS, SystematicBias

    model = load_model(CELLS / "sim_calibration.json")
    data = read_data(CELLS / "sim_calibration_data.json")
    assert model.meta["data"]["hash"] == data.hash()
    # where the seams lie: on the table in front of the robot, up to 12 cm high, as far as a
    # moving workpiece goes (robot y +-0.3 m); the sensor's systematic error is what the model corrects
    rng = np.random.default_rng(1)
    robot_pts = rng.uniform([0.30, -0.30, 0.0], [0.60, 0.30, 0.12], (500, 3))
    T = sim_cell.camera_to_robot()
    cam = (robot_pts - T[:3, 3]) @ T[:3, :3]
    r = np.linalg.norm(cam, axis=1)
    b = SystematicBias().bias_at(cam, CAMERAS["kinect_v2"].intrinsics)
    measured = cam * ((r + b) / r)[:, None]
    err_mm = np.linalg.norm(model.apply(measured) - robot_pts, axis=1) * 1000
    assert np.sqrt(np.mean(err_mm ** 2)) < 0.6
    assert err_mm.max() < 1.5
    # and an uncorrected rigid transform would be off by millimetres: the check can fail
    rigid_mm = np.linalg.norm(measured @ T[:3, :3].T + T[:3, 3] - robot_pts, axis=1) * 1000
    assert np.sqrt(np.mean(rigid_mm ** 2)) > 3.0


def test_default_cell_names_the_bundled_model_beside_it():
    from weldseam.graph._graphfile import load_graph

    graph = load_graph(DEFAULT_GRAPH)
    assert set(graph.nodes) == {"camera", "seam", "calib", "robot", "score"}
    model = graph.nodes["calib"].params["model"]
    assert model == str(CELLS.resolve() / "sim_calibration.json")
    assert graph.report == {"end_to_end": "robot/command_out", "seams": "seam/seam",
                            "commands": "robot/command_out", "tracking": "score"}
    assert graph.nodes["camera"].params["camera_to_world"] == "cell"


def test_track_without_sim_is_one_usage_line():
    r = run_cli("track", timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert r.stderr.startswith("error:") and "--sim" in r.stderr
    r = run_cli("track", "--sim", "--family", "teapot", timeout=60)
    assert r.returncode == 2 and "unknown family 'teapot'" in r.stderr and "Traceback" not in r.stderr
