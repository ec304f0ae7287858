"""Defence in depth on the Modbus surface: real pymodbus TCP on 127.0.0.1 against the simulated Trio.

What a hostile but fair master on the cell network can do with register writes,
and what the driver refuses before anything is sent. The box is written out here
(the robot node's default workspace), not taken from the code under test.
"""

from __future__ import annotations

import socket

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from weldseam.robot import ReachabilityError
from weldseam.robot.modbus_surface import ModbusSurface
from weldseam.robot.trio import TrioModbusController
from weldseam.robot.trio import registers as R
from weldseam.robot.trio.server import TrioSimServer

BOX_LO = np.array([0.15, -0.45, -0.10])
BOX_HI = np.array([0.80, 0.45, 0.50])
TOL = 1e-6


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _in_box(p) -> bool:
    p = np.asarray(p, dtype=float)
    return bool(np.all(np.isfinite(p)) and np.all(p >= BOX_LO - TOL) and np.all(p <= BOX_HI + TOL))


@pytest.fixture(scope="module")
def surface():
    with ModbusSurface() as s:
        yield s


class Recorder:
    """Everything the property looks at, per servo period."""

    def __init__(self):
        self.tips: list[np.ndarray] = []
        self.acks: list[tuple[int, int, np.ndarray]] = []

    def __call__(self, tip, acked):
        self.tips.append(tip)
        self.acks.extend(acked)


# -- the property: no sequence of register writes moves the arm outside its box ----------

_near_box = st.tuples(st.floats(0.0, 950.0), st.floats(-600.0, 600.0), st.floats(-250.0, 650.0))
_wall = st.sampled_from([150.0, 800.0, -450.0, 450.0, -100.0, 500.0]).flatmap(
    lambda w: st.floats(w - 3.0, w + 3.0))
_odd = st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e30, -1e30])
_xyz = st.one_of(_near_box, _near_box, _near_box, st.tuples(_wall, _wall, _wall),
                 st.tuples(st.one_of(_wall, _odd), st.floats(-900.0, 900.0), st.one_of(_wall, _odd)))
_speed = st.one_of(st.floats(1.0, 400.0), st.floats(1.0, 400.0), st.floats(-10.0, 0.0), st.floats(400.0, 700.0),
                   st.just(1e6))
_block = st.builds(lambda seq, xyz, d, speed, flags: ("block", seq, [*xyz, *d, speed, flags]),
                   st.one_of(st.just("next"), st.just("next"), st.just("same"), st.floats(-5, 50)),
                   _xyz, st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), _speed,
                   st.sampled_from([0.0, 1.0, 2.0, 3.0]))
_raw = st.tuples(st.just("write"), st.integers(0, R.MAP_LEN + 3),
                 st.lists(st.sampled_from([0.0, 1.0, -1.0, 7358.25, 1e9, float("nan")]), min_size=1, max_size=3))
_op = st.one_of(_block, _block, _raw, st.just(("heartbeat",)), st.just(("stop",)), st.just(("reset",)),
                st.tuples(st.just("run"), st.integers(1, 60)))


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(ops=st.lists(_op, min_size=1, max_size=10), heartbeat_first=st.booleans())
def test_no_register_write_sequence_moves_the_arm_outside_its_box(surface, ops, heartbeat_first):
    seen = Recorder()
    surface.run_sequence(([("heartbeat",)] if heartbeat_first else []) + ops, seen, settle_scans=40)
    accepted_outside = [t.tolist() for _, code, t in seen.acks if code == R.ACK_OK and not _in_box(t)]
    assert accepted_outside == []
    assert all(_in_box(t) for t in seen.tips), "the tip left the workspace box"


def test_the_property_rig_can_see_a_move():
    """The property is not vacuous: a plain in-box block with a heartbeat does move the arm."""
    with ModbusSurface() as s:
        seen = Recorder()
        beating = [("heartbeat",), ("run", 50)] * 6          # a live master: a heartbeat every 0.2 s
        s.run_sequence([("heartbeat",), ("block", "next", [500.0, 50.0, 100.0, 0, 0, 0, 100.0, 0.0])] + beating,
                       seen)
        assert [code for _, code, _ in seen.acks] == [R.ACK_OK]
        np.testing.assert_allclose(seen.tips[-1], [0.5, 0.05, 0.1], atol=1e-6)


# -- each layer on its own ------------------------------------------------------------

@pytest.fixture
def virtual_server():
    srv = TrioSimServer("127.0.0.1", _free_port(), clock="virtual", repeatability_m=0.0).start()
    yield srv
    srv.stop()


def test_driver_refuses_a_target_below_the_floor_before_sending_it(virtual_server):
    srv = virtual_server
    with TrioModbusController("127.0.0.1", srv.port) as ctrl:
        with pytest.raises(ReachabilityError, match="outside the workspace box"):
            ctrl.move_to([0.45, 0.0, -0.25], None, 0.02)
        with pytest.raises(ValueError, match="exceeds the limit"):
            ctrl.move_to([0.45, 0.0, 0.1], None, 2.0)
        block = srv.vr[srv.regmap.vr_base:srv.regmap.vr_base + R.CMD_LEN]
    assert block == [0.0] * R.CMD_LEN          # nothing reached the command block
    assert srv.program.executed == [] and srv.program.rejected == []


def _raw_client(port):
    from pymodbus.client import ModbusTcpClient

    c = ModbusTcpClient("127.0.0.1", port=port, timeout=2.0, retries=0)
    assert c.connect()
    return c


def test_controller_refuses_out_of_box_blocks_and_moves_without_a_heartbeat(virtual_server):
    srv, m = virtual_server, virtual_server.regmap
    c = _raw_client(srv.port)
    try:
        home = srv.arm.arm.forward(srv.arm.q_cmd)[0]
        # a well-formed block, but no heartbeat ever sent: refused
        c.write_registers(m.address(R.CMD_SEQ), m.encode([1, 500, 0, 100, 0, 0, 0, 50, 0, 1]), device_id=1)
        srv.advance(2)
        assert srv.program.ack_code == R.ACK_NO_HEARTBEAT
        # with a heartbeat: the floor is the box's, not the arm's reach
        c.write_registers(m.address(R.PC_HEARTBEAT), m.encode([1]), device_id=1)
        c.write_registers(m.address(R.CMD_SEQ), m.encode([2, 450, 0, -250, 0, 0, 0, 50, 0, 2]), device_id=1)
        srv.advance(2)
        assert srv.program.ack_code == R.ACK_OUTSIDE_BOX
        c.write_registers(m.address(R.CMD_SEQ), m.encode([3, 450, 0, 100, 0, 0, 0, 5000, 0, 3]), device_id=1)
        srv.advance(2)
        assert srv.program.ack_code == R.ACK_TOO_FAST
        srv.advance(250)
        np.testing.assert_allclose(srv.arm.arm.forward(srv.arm.q_cmd)[0], home, atol=1e-9)
        assert srv.program.executed == []
    finally:
        c.close()


def test_watchdog_is_on_from_the_start_and_cannot_be_switched_off(virtual_server):
    srv, m = virtual_server, virtual_server.regmap
    c = _raw_client(srv.port)
    try:
        c.write_registers(m.address(R.WATCHDOG_MS), m.encode([0.0]), device_id=1)     # "off"
        c.write_registers(m.address(R.PC_HEARTBEAT), m.encode([1]), device_id=1)
        c.write_registers(m.address(R.CMD_SEQ), m.encode([1, 500, 300, 100, 0, 0, 0, 20, 0, 1]), device_id=1)
        srv.advance(2)
        assert srv.program.ack_code == R.ACK_OK
        read = m.decode(c.read_holding_registers(m.address(R.WATCHDOG_MS), count=2, device_id=1).registers)
        assert read == [R.WATCHDOG_DEFAULT_MS]
        # 300 mm at 20 mm/s takes 15 s; the heartbeat never changes again, so the arm stops
        srv.advance(int(2.0 * srv.arm.rate_hz))
        assert srv.arm.fault_code == R.FAULT_WATCHDOG and not srv.arm.planner.moving
        travelled = np.linalg.norm(srv.arm.arm.forward(srv.arm.q_cmd)[0][:2] - [0.5, 0.3])
        assert travelled > 0.2                                     # stopped far from the target
    finally:
        c.close()


def test_controller_owned_registers_are_read_only_and_a_stale_magic_cannot_lock_out_a_driver(virtual_server):
    srv, m = virtual_server, virtual_server.regmap
    c = _raw_client(srv.port)
    try:
        for off, value in ((R.MAGIC, 1.0), (R.ACK_SEQ, 0.0), (R.STATUS, 0.0), (R.POS_X, 0.0)):
            rr = c.write_registers(m.address(off), m.encode([value]), device_id=1)
            assert rr.isError(), f"write to VR +{off} accepted"
        assert srv.writes_refused == 4
    finally:
        c.close()
    # what the BASIC program faces: no Modbus guard, the write lands in the VR; the next scan rewrites it
    srv.vr[srv.regmap.vr_base + R.MAGIC] = 1.0
    srv.vr[srv.regmap.vr_base + R.ACK_SEQ] = 99.0
    import threading

    ticking = threading.Event()

    def scan_while_connecting():
        while not ticking.wait(0.004):
            srv.advance(1)

    t = threading.Thread(target=scan_while_connecting, daemon=True)
    t.start()
    try:
        with TrioModbusController("127.0.0.1", srv.port) as ctrl:
            seq = ctrl.move_to([0.5, 0.0, 0.12], None, 0.05)
        assert seq == 1                      # numbering from the program's own ACK_SEQ, not the 99 written
    finally:
        ticking.set()
        t.join()


def test_driver_refuses_a_watchdog_that_is_off():
    with pytest.raises(ValueError, match="watchdog_ms"):
        TrioModbusController("127.0.0.1", 1, watchdog_ms=0)


def test_the_basic_program_holds_the_same_box_watchdog_and_ack_codes_as_the_emulator():
    """What runs on a real Trio must refuse what the simulator refuses (checked by reading its text)."""
    import re

    from weldseam.robot.trio import basic_program

    text = basic_program()
    const = {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\w+) = (-?[\d.]+)", text, re.M)}
    assert [const[k] for k in ("xmin", "ymin", "zmin")] == [v * 1000 for v in BOX_LO]
    assert [const[k] for k in ("xmax", "ymax", "zmax")] == [v * 1000 for v in BOX_HI]
    assert (const["wddef"], const["wdmin"], const["wdmax"]) == (R.WATCHDOG_DEFAULT_MS, R.WATCHDOG_MIN_MS,
                                                                R.WATCHDOG_MAX_MS)
    assert const["vmax"] == 500
    for code in (R.ACK_OUTSIDE_BOX, R.ACK_TOO_FAST, R.ACK_NO_HEARTBEAT):
        assert f"code = {code}" in text
    # the handshake compares with the program's own ACK_SEQ, never the register a client can write
    assert "seq = ackseq + 1" in text and "VR(vb + 20) + 1" not in text
