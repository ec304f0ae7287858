"""The simulated 5-DOF arm: kinematics, motion model and controller behaviour (virtual clock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from weldseam.robot import (
    Arm,
    ControllerFault,
    ReachabilityError,
    SimController,
    Target,
    open_controller,
)
from weldseam.robot.kinematics import IKFailure
from weldseam.robot.motion import CartesianPlanner, PlannerLimits

DOWN = np.array([0.0, 0.0, -1.0])


def _seam(n=161):
    """A curved seam on the table, 1 mm class spacing, 80 mm long."""
    t = np.linspace(0.0, 1.0, n)
    return np.stack([0.42 + 0.08 * t, 0.03 * np.sin(2.5 * t) - 0.01, 0.04 + 0.01 * t * t], axis=1)


def _dist_to_polyline(points, poly):
    a, b = poly[:-1], poly[1:]
    ab = b - a
    out = []
    for p in points:
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
        out.append(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
    return np.array(out)


@pytest.fixture
def ctrl():
    c = SimController(clock="virtual")
    c.connect()
    yield c
    c.close()


def test_ik_round_trip_across_the_workspace():
    arm = Arm()
    rng = np.random.default_rng(7)
    for _ in range(400):
        q = rng.uniform(arm.lower, arm.upper)
        p, d = arm.forward(q)
        seed = rng.uniform(arm.lower, arm.upper)
        q_ik = arm.inverse(p, d, seed=seed)
        assert arm.within_limits(q_ik)
        p2, d2 = arm.forward(q_ik)
        np.testing.assert_allclose(p2, p, atol=1e-9)
        np.testing.assert_allclose(d2, d, atol=1e-9)


def test_ik_reports_what_is_out_of_reach():
    arm = Arm()
    with pytest.raises(IKFailure, match="out of reach"):
        arm.inverse([1.5, 0.0, 0.2], DOWN)
    # a torch axis 80 deg off the arm plane is beyond the 45 deg bent neck
    side = np.array([0.0, math.sin(math.radians(80)), -math.cos(math.radians(80))])
    with pytest.raises(IKFailure, match="arm plane"):
        arm.inverse([0.5, 0.0, 0.1], side)


def test_trace_follows_the_path_at_the_set_speed(ctrl):
    path = _seam()
    ctrl.move_to(path[0] + [0, 0, 0.03], DOWN, 0.05)
    ctrl.move_to(path[0], DOWN, 0.02)
    ctrl.wait_idle()
    ctrl.trace = []
    speed = 0.012
    state = ctrl.stream([Target(p, None, speed, blend=True) for p in path[1:]]).run(timeout=60)
    np.testing.assert_allclose(state.position, path[-1], atol=1e-6)
    t = np.array([s[0] for s in ctrl.trace])
    tips = np.array([s[1] for s in ctrl.trace])
    assert _dist_to_polyline(tips, path).max() < 1e-4            # within 0.1 mm of the seam
    # the middle of the trace runs at the commanded speed (simulated clock)
    v = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(t)
    mid = v[len(v) // 4: 3 * len(v) // 4]
    assert abs(np.median(mid) - speed) < 0.02 * speed
    # and the arm stays within its joint limits and speed limits all the way
    assert np.all(ctrl.sim.max_joint_speed_seen <= ctrl.arm.max_speed * 1.001)


def test_unreachable_target_is_refused_and_the_arm_does_not_move(ctrl):
    before = ctrl.position()
    with pytest.raises(ReachabilityError):
        ctrl.move_to([1.4, 0.0, 0.1], DOWN, 0.02)
    ctrl.advance(0.5)
    np.testing.assert_allclose(ctrl.position(), before, atol=1e-12)
    assert ctrl.state().fault is None          # a refused move is not a fault
    seq = ctrl.move_to(before + [0.0, 0.02, 0.0], None, 0.02)
    ctrl.wait_seq(seq)
    np.testing.assert_allclose(ctrl.position(), before + [0.0, 0.02, 0.0], atol=1e-9)


def test_joint_limits_are_respected():
    arm = Arm()
    rng = np.random.default_rng(3)
    beyond = None
    for _ in range(500):        # a pose only reachable with the waist beyond +-170 deg
        q = rng.uniform(arm.lower, arm.upper)
        q[0] = math.radians(rng.uniform(172.0, 188.0))
        p, d = arm.forward(q)
        if not arm.solutions(p, d):
            beyond = (p, d)
            break
    assert beyond is not None
    ctrl = SimController(clock="virtual")
    ctrl.connect()
    before = ctrl.state().joints
    with pytest.raises(ReachabilityError):
        ctrl.move_to(beyond[0], beyond[1], 0.05)
    np.testing.assert_allclose(ctrl.state().joints, before)
    # every IK solution the controller may pick lies within the limits
    for _ in range(200):
        q = rng.uniform(arm.lower, arm.upper)
        for s in arm.solutions(*arm.forward(q)):
            assert np.all(s >= arm.lower - 1e-9) and np.all(s <= arm.upper + 1e-9)


def test_fast_move_past_the_waist_axis_faults_on_joint_speed():
    arm = Arm()
    start = np.array([0.06, -0.03, -0.02])          # bend point 30 mm beside the waist axis
    end = start + [-0.12, 0.0, 0.0]
    # next to the waist axis, outside any welding box: the arm's reach, not a workspace, limits it here
    ctrl = SimController(clock="virtual", joints=arm.inverse(start, DOWN), workspace=None)
    ctrl.connect()
    with pytest.raises(ControllerFault, match="joint 1 speed limit"):
        ctrl.move_to(end, DOWN, 0.4)
        ctrl.wait_idle()
    s = ctrl.state()
    assert not s.moving and s.buffered == 0
    assert np.all(ctrl.sim.max_joint_speed_seen <= arm.max_speed * 1.001)   # never commanded faster
    ctrl.reset()
    ctrl.move_to(end, DOWN, 0.02)                   # the same line slowly is fine
    ctrl.wait_idle(timeout=30)
    np.testing.assert_allclose(ctrl.position(), end, atol=1e-9)
    assert np.all(ctrl.sim.max_joint_speed_seen <= arm.max_speed * 1.001)


def test_stop_halts_and_refuses_moves_until_reset(ctrl):
    path = _seam()
    ctrl.move_to(path[0], DOWN, 0.05)
    ctrl.wait_idle()
    stream = ctrl.stream([Target(p, None, 0.02, blend=True) for p in path[1:]])
    for _ in range(100):
        stream.feed()
        ctrl.advance(0.02)
    ctrl.stop()
    ctrl.advance(0.2)
    s = ctrl.state()
    assert not s.moving and s.buffered == 0 and s.fault == "stop requested"
    stopped_at = s.position
    assert np.linalg.norm(stopped_at - path[-1]) > 0.02          # stopped well before the end
    with pytest.raises(ControllerFault):
        ctrl.move_to(path[-1], None, 0.02)
    ctrl.advance(0.5)
    np.testing.assert_allclose(ctrl.position(), stopped_at, atol=1e-12)
    ctrl.reset()
    seq = ctrl.move_to(path[-1], None, 0.02)
    ctrl.wait_seq(seq, timeout=30)
    np.testing.assert_allclose(ctrl.position(), path[-1], atol=1e-9)


def test_planner_accelerates_within_limits_and_stops_at_unblended_ends():
    lim = PlannerLimits(accel=0.5)
    pl = CartesianPlanner([0.5, 0.0, 0.1], DOWN, lim)
    pl.append(1, [0.52, 0.0, 0.1], None, 0.05, blend=False)
    pl.append(2, [0.54, 0.0, 0.1], None, 0.05, blend=True)
    pl.append(3, [0.56, 0.0, 0.1], None, 0.05, blend=False)
    dt = 1 / 250
    speeds, done = [], []
    while pl.moving:
        pl.step(dt)
        speeds.append(pl.speed)
        done.append(pl.seq_done)
    speeds = np.array(speeds)
    assert np.all(np.abs(np.diff(speeds)) <= lim.accel * dt * 1.05)   # 5 %: the last period lands on the end point
    assert speeds.max() <= 0.05 + 1e-12
    first_done = done.index(1)
    assert speeds[first_done] == 0.0                     # at rest where move 1 ends
    second_done = done.index(2)
    assert speeds[second_done] > 0.04                    # blended through the end of move 2
    np.testing.assert_allclose(pl.pose[0], [0.56, 0.0, 0.1], atol=1e-12)


def test_repeatability_noise_has_the_configured_size():
    ctrl = SimController(clock="virtual", repeatability_m=1e-4, seed=5)
    ctrl.connect()
    tips = []
    for _ in range(400):
        ctrl.advance(0.05)
        tips.append(ctrl.position())
    spread = np.linalg.norm(np.array(tips) - np.mean(tips, axis=0), axis=1)
    assert 1e-5 < np.percentile(spread, 99) < 1.5e-4
    exact = open_controller("sim:virtual")
    exact.connect()
    assert np.ptp([exact.position()[0] for _ in range(3)]) == 0.0
