"""Seam tracing and tracking on the simulated arm (virtual clock, deterministic)."""

from __future__ import annotations

import numpy as np
import pytest

from weldseam.robot import ControllerDisconnected, SimController
from weldseam.robot.tracker import SeamTracker, TrackerParams, resample_path, seam_shift

EPOCH = 1000.0


def _seam(n=61):
    t = np.linspace(0.0, 1.0, n)
    return np.stack([0.40 + 0.06 * t, -0.15 + 0.02 * np.sin(3 * t), np.full(n, 0.03)], axis=1)


def _dist(tip, poly):
    a, b = poly[:-1], poly[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", tip - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.min(np.linalg.norm(a + u[:, None] * ab - tip, axis=1)))


class Cell:
    """Camera frames of a (moving) seam delivered with latency, the tracker ticked at 125 Hz."""

    def __init__(self, velocity_mm_s=(0.0, 0.0, 0.0), mode="track", noise=2e-4, fps=15.0, latency=0.06,
                 seed=0, seam=None, **params):
        self.ctrl = SimController(clock="virtual")
        self.ctrl.connect()
        self.clock = lambda: EPOCH + self.ctrl.sim.t
        self.tracker = SeamTracker(self.ctrl, TrackerParams(mode=mode, speed=0.02, **params), clock=self.clock)
        self.base = _seam() if seam is None else seam
        self.v = np.asarray(velocity_mm_s) / 1000.0
        self.noise, self.fps, self.latency = noise, fps, latency
        self.rng = np.random.default_rng(seed)
        self.next_capture = EPOCH
        self.queue = []
        self.errors = []
        self.camera_on = True
        self.frame_id = "robot_base"

    def true_seam(self, t):
        return self.base + self.v * (t - EPOCH)

    def step(self):
        now = self.clock()
        if self.camera_on and now >= self.next_capture:
            cap = self.next_capture
            self.queue.append((cap + self.latency, cap,
                               self.true_seam(cap) + self.rng.normal(0, self.noise, self.base.shape)))
        if now >= self.next_capture:
            self.next_capture += 1.0 / self.fps
        while self.queue and self.queue[0][0] <= now:
            _, cap, path = self.queue.pop(0)
            self.tracker.on_seam(path, None, int(cap * 1e9), self.frame_id, {"status": "ok"})
        self.tracker.tick()
        self.ctrl.advance(0.008)
        if self.tracker.phase == "trace":
            self.errors.append(_dist(self.ctrl.position(), self.true_seam(self.clock())))

    def run(self, seconds=30.0, until=None):
        end = self.clock() + seconds
        while self.clock() < end:
            self.step()
            if until is not None and until(self):
                return True
            if self.tracker.traces_done or self.tracker.phase == "stopped":
                return True
            if until is None and self.tracker.phase == "held":
                return True
        return False


def test_resampling_keeps_the_path_and_smoothing_removes_jitter():
    path = _seam()
    pts, s = resample_path(path, 0.001)
    assert np.allclose(np.diff(s), s[1] - s[0]) and s[1] - s[0] <= 0.001
    assert max(_dist(p, path) for p in pts) < 1e-9
    noisy = path + np.random.default_rng(0).normal(0, 3e-4, path.shape)
    smooth, s2 = resample_path(noisy, 0.001, smooth=0.004)
    err = [_dist(p, path) for p in smooth[3:-3]]
    assert np.sqrt(np.mean(np.square(err))) < 2.5e-4
    assert abs(s2[-1] - s[-1]) < 0.002          # length measured on the smoothed path


def test_seam_shift_recovers_a_translation():
    path = _seam()
    shift = np.array([0.004, -0.007, 0.001])
    noisy = path + shift + np.random.default_rng(1).normal(0, 2e-4, path.shape)
    np.testing.assert_allclose(seam_shift(path, noisy), shift, atol=3e-4)


def test_static_trace_follows_the_seam():
    cell = Cell(mode="trace", noise=0.0)
    assert cell.run()
    tr = cell.tracker
    assert tr.traces_done == 1 and tr.fault is None
    assert len(cell.errors) > 300 and max(cell.errors) < 2e-4
    # one trace only, although the static seam keeps arriving
    for _ in range(250):
        cell.step()
        assert cell.tracker.phase == "idle" and tr.traces_done == 1


def test_tracking_a_seam_moving_at_30_mm_s():
    cell = Cell(velocity_mm_s=(0.0, 30.0, 0.0), mode="track")
    assert cell.run()
    tr = cell.tracker
    assert tr.traces_done == 1 and tr.fault is None and tr.retargets > 20
    err = np.array(cell.errors)
    assert np.sqrt(np.mean(err ** 2)) < 5e-4 and err.max() < 2e-3
    np.testing.assert_allclose(tr.status()["velocity"], [0.0, 0.03, 0.0], atol=1.5e-3)


def test_watchdog_holds_tracking_when_the_seam_stream_stops_until_a_fresh_seam():
    cell = Cell(velocity_mm_s=(0.0, 10.0, 0.0), mode="track", seam_timeout=0.5)
    assert cell.run(until=lambda c: c.tracker.progress() > 0.3)
    cell.camera_on = False
    cell.queue.clear()
    assert cell.run(seconds=5.0)
    tr = cell.tracker
    assert tr.phase == "held" and "no fresh seam" in tr.fault
    cell.ctrl.advance(0.5)
    st = cell.ctrl.state()
    assert not st.moving and st.buffered == 0
    progress_at_hold = tr.progress()
    assert progress_at_hold < 0.9
    held = st.position
    # a seam captured before the hold (late in transit) does not end it
    stale = cell.true_seam(cell.clock() - 2.0)
    assert not tr.on_seam(stale, None, int((cell.clock() - 2.0) * 1e9), "robot_base", {"status": "ok"})
    for _ in range(125):
        cell.step()
    np.testing.assert_allclose(cell.ctrl.position(), held, atol=1e-12)   # nothing moves by itself
    # the camera comes back: the trace continues where it stopped, on the moved seam, to its end
    cell.camera_on = True
    cell.next_capture = cell.clock()
    cell.errors.clear()
    assert cell.run(seconds=30.0, until=lambda c: c.tracker.traces_done >= 1)
    assert tr.phase == "idle" and tr.fault is None and tr.holds == 1
    assert np.percentile(cell.errors, 90) < 0.002     # the torch followed the moved seam after the hold


def test_a_fresh_seam_during_the_holds_deceleration_resumes_from_rest_and_forward():
    cell = Cell(mode="track", seam_timeout=0.3)
    assert cell.run(until=lambda c: c.tracker.phase == "trace" and c.tracker.progress() > 0.3)
    tr = cell.tracker
    tr.on_source_lost("node 'seam' reported down: test")
    assert tr.phase == "held"
    tr.tick()
    assert cell.ctrl.state().moving                   # still decelerating from 20 mm/s
    # a seam captured after the hold arrives at once (a false alarm): no new moves before rest
    now = cell.clock()
    assert tr.on_seam(cell.true_seam(now), None, int(now * 1e9), "robot_base", {"status": "ok"})
    assert tr.phase == "held"
    while cell.ctrl.state().moving:
        tr.tick()
        assert tr.phase == "held"
        cell.ctrl.advance(0.004)
    at_rest = cell.ctrl.position()
    tr.tick()
    assert tr.phase == "trace" and tr.fault is None
    # the first move goes on along the seam from where the torch stopped, never back along it
    first = tr._pending[0].target.position if tr._pending else tr._sent[0].target.position
    assert first[0] >= at_rest[0] - 1e-4
    cell.queue.clear()
    assert cell.run(seconds=30.0, until=lambda c: c.tracker.traces_done >= 1)
    assert tr.fault is None and tr.holds == 1


def test_targets_outside_the_workspace_are_refused_before_moving():
    cell = Cell(mode="trace", workspace_hi=(0.45, 0.45, 0.5))      # the seam runs to x = 0.46
    start = cell.ctrl.position()
    cell.run(seconds=3.0)
    tr = cell.tracker
    assert tr.phase == "stopped" and "outside the workspace" in tr.fault
    np.testing.assert_allclose(cell.ctrl.position(), start, atol=1e-12)


def test_seam_not_in_the_robot_frame_never_moves_the_arm():
    cell = Cell(mode="trace")
    cell.frame_id = "camera"
    start = cell.ctrl.position()
    cell.run(seconds=2.0)
    assert cell.tracker.seams_refused > 10 and cell.tracker.seams_used == 0
    assert "calibration" in cell.tracker.last_note
    np.testing.assert_allclose(cell.ctrl.position(), start, atol=1e-12)


def test_stop_command_halts_and_resume_and_start_trace_again():
    cell = Cell(mode="trace", noise=0.0)
    assert cell.run(until=lambda c: c.tracker.progress() > 0.2)
    cell.tracker.on_command("stop")
    assert cell.tracker.phase == "stopped"
    cell.ctrl.advance(0.2)
    assert not cell.ctrl.state().moving
    cell.tracker.on_command("resume")
    cell.tracker.on_command("start")
    assert cell.tracker.phase == "approach"
    assert cell.run(until=lambda c: c.tracker.traces_done == 1)
    assert cell.tracker.traces_done == 1 and cell.tracker.fault is None


class _Unplugged:
    """Wraps a controller; after ``cut()`` every call raises ControllerDisconnected."""

    def __init__(self, inner):
        self.inner, self.cut_off = inner, False

    def cut(self):
        self.cut_off = True

    def __getattr__(self, name):
        attr = getattr(self.inner, name)
        if callable(attr) and self.cut_off:
            def dead(*a, **k):
                raise ControllerDisconnected("no answer")
            return dead
        return attr


def test_controller_that_stops_answering_stops_the_trace():
    cell = Cell(mode="trace", noise=0.0, controller_timeout=0.3)
    wrapped = _Unplugged(cell.ctrl)
    cell.tracker.ctrl = wrapped
    assert cell.run(until=lambda c: c.tracker.progress() > 0.2)
    wrapped.cut()
    t0 = cell.clock()
    while cell.clock() - t0 < 2.0 and cell.tracker.phase != "stopped":
        cell.tracker.tick()
        cell.ctrl.advance(0.008)
    assert cell.tracker.phase == "stopped" and "not answering" in cell.tracker.fault


def test_one_wild_seam_while_tracking_is_refused_and_the_trace_goes_on():
    """A seam 1 m off (a wrong measurement) would carry the re-planned trace out of the box:
    the tracker refuses that seam, keeps the checked plan and finishes the trace; it does
    not stop the cell for an operator, and the arm never leaves the box."""
    cell = Cell(mode="track", noise=0.0)
    assert cell.run(until=lambda c: c.tracker.phase == "trace" and c.tracker.progress() > 0.3)
    tr = cell.tracker
    used, refused, retargets = tr.seams_used, tr.seams_refused, tr.retargets
    lo, hi = np.asarray(tr.p.workspace_lo), np.asarray(tr.p.workspace_hi)
    assert not tr.on_seam(cell.true_seam(cell.clock()) + [1.0, -1.5, -1.0], None, int(cell.clock() * 1e9),
                          "robot_base", {"status": "ok"})
    assert tr.phase == "trace" and tr.fault is None
    assert tr.seams_refused == refused + 1 and tr.seams_used == used and tr.retargets == retargets
    assert "max_work_speed" in tr.last_note and not tr.last_note.startswith("seam refused")
    tips = []
    while cell.clock() < EPOCH + 60 and not tr.traces_done and tr.phase != "stopped":
        cell.step()
        tips.append(cell.ctrl.position())
    assert tr.traces_done == 1 and tr.fault is None
    tips = np.array(tips)
    assert np.all(tips >= lo - 1e-9) and np.all(tips <= hi + 1e-9)
    assert np.median(cell.errors) < 1e-3


def test_one_wrong_but_plausible_seam_does_not_set_the_workpiece_velocity():
    """A static seam with one measurement 8 mm off (120 mm/s at 15 frames/s: below
    max_work_speed, so it is used): the velocity estimate stays near zero, as a median of
    slopes must, and the trace stays on the seam."""
    cell = Cell(mode="track", noise=0.0)
    assert cell.run(until=lambda c: c.tracker.phase == "trace" and c.tracker.progress() > 0.2)
    tr = cell.tracker
    while not cell.queue:
        cell.step()
    arrival, capture, path = cell.queue[0]
    cell.queue[0] = (arrival, capture, path + [0.0, 0.008, 0.0])
    used = tr.seams_used
    speeds = []
    while cell.clock() < EPOCH + 60 and not tr.traces_done and tr.phase != "stopped":
        cell.step()
        speeds.append(np.linalg.norm(tr.status()["velocity"]))
    assert tr.traces_done == 1 and tr.fault is None and tr.seams_refused == 0 and tr.seams_used > used
    assert max(speeds) < 2e-3                       # m/s; a least-squares slope gives ~17 mm/s
    assert np.percentile(cell.errors, 90) < 1e-3


def test_a_tracking_trace_that_would_leave_the_box_waits_for_a_seam_that_does_not():
    """Tracking, a new trace is planned on every arriving seam until one passes the safety
    check: seams whose trace leaves the box are refused (the arm does not move, the cell
    does not stop), and the first seam inside it is traced."""
    cell = Cell(mode="track", noise=0.0, workspace_hi=(0.5, 0.45, 0.5))   # the seam runs to x = 0.46
    outside = np.array([0.06, 0.0, 0.0])
    cell.base = _seam() + outside
    start = cell.ctrl.position()
    cell.run(seconds=2.0)
    tr = cell.tracker
    assert tr.phase == "idle" and tr.fault is None and tr.seams_refused >= 10
    assert "safety check" in tr.last_note and "outside the workspace" in tr.last_note
    np.testing.assert_allclose(cell.ctrl.position(), start, atol=1e-12)
    cell.base = _seam()
    assert cell.run(seconds=60.0, until=lambda c: c.tracker.traces_done >= 1)
    assert tr.traces_done == 1 and tr.fault is None
    assert np.percentile(cell.errors, 90) < 1e-3
