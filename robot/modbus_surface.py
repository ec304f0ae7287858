"""A rig for hostile register writes against the simulated Trio controller, over real Modbus TCP.

:class:`ModbusSurface` serves :class:`weldseam.robot.trio.TrioSimServer` on a virtual
clock (the program scans only when told to, so a run is deterministic and as fast
as the CPU goes) and writes to it with pymodbus's TCP client exactly as any Modbus
master on the cell network could. An *operation* is one of

=========================== ==========================================================
``("block", seq, values)``  a command block VR +0..+9: ``seq`` is "next" (ACK_SEQ + 1,
                            what the program takes), "same" or a number; ``values`` the
                            8 fields X Y Z (mm), DX DY DZ, SPEED (mm/s), FLAGS
``("write", offset, vals)`` raw floats at VR ``vr_base + offset`` (any offset, owned or not)
``("heartbeat",)``          bump PC_HEARTBEAT
``("stop",)``, ``("reset",)`` bump STOP_REQ / RESET_REQ
``("run", scans)``          let the program and the arm run ``scans`` servo periods
=========================== ==========================================================

:meth:`ModbusSurface.run_sequence` applies operations and calls back after every
servo period with the tip position and whatever the program acknowledged, which is
what a property ("no sequence of writes moves the arm outside its box") is checked
on. ``weldseam bench safety`` drives it with random sequences; the test suite with
hypothesis.
"""

from __future__ import annotations

import logging
import socket
from typing import Callable, Sequence

import numpy as np

from weldseam.robot.trio import registers as R

__all__ = ["ModbusSurface", "random_sequence"]

ScanCallback = Callable[[np.ndarray, list[tuple[int, int, np.ndarray]]], None]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ModbusSurface:
    """A virtual-clock TrioSimServer on 127.0.0.1 and a raw Modbus TCP client (context manager)."""

    def __init__(self, vr_base: int = 100):
        from weldseam.robot.trio.server import TrioSimServer

        self.server = TrioSimServer("127.0.0.1", _free_port(), clock="virtual", repeatability_m=0.0,
                                    regmap=R.RegisterMap(vr_base, 2, "little"))
        self.map = self.server.regmap
        self.client = None
        self.sequences = 0
        self.writes = 0
        self.writes_refused = 0
        self.scans = 0

    def __enter__(self) -> "ModbusSurface":
        from pymodbus.client import ModbusTcpClient

        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        self.server.start()
        self.client = ModbusTcpClient("127.0.0.1", port=self.server.port, timeout=2.0, retries=0)
        if not self.client.connect():
            self.server.stop()
            raise OSError("the simulated controller does not answer on 127.0.0.1")
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        self.server.stop()

    # -- state -----------------------------------------------------------------------
    def reset_controller(self) -> None:
        """A fresh arm and program (power cycle), same server and connection."""
        from weldseam.robot.sim import SimArm
        from weldseam.robot.trio.server import TrioProgram

        srv = self.server
        with srv.lock:
            srv.arm = SimArm(repeatability_m=0.0)
            for i in range(len(srv.vr)):
                srv.vr[i] = 0.0
            srv.program = TrioProgram(srv.arm, srv.vr, self.map.vr_base)

    def tip(self) -> np.ndarray:
        with self.server.lock:
            arm = self.server.arm
            return arm.arm.forward(arm.q_cmd)[0]

    def _vr(self, offset: int) -> float:
        return self.server.vr[self.map.vr_base + offset]

    # -- operations ------------------------------------------------------------------
    def _write(self, offset: int, values: Sequence[float]) -> bool:
        rr = self.client.write_registers(self.map.address(offset), self.map.encode(values), device_id=1)
        self.writes += 1
        if rr.isError():
            self.writes_refused += 1
            return False
        return True

    def _counter(self, offset: int) -> None:
        self._write(offset, [(self._vr(offset) + 1) % (1 << 24)])

    def apply(self, op: tuple, on_scan: ScanCallback | None = None) -> None:
        kind = op[0]
        if kind == "block":
            _, seq, values = op
            if seq == "next":
                seq = self._vr(R.ACK_SEQ) + 1
            elif seq == "same":
                seq = self._vr(R.ACK_SEQ)
            self._write(R.CMD_SEQ, [seq, *values, seq])
        elif kind == "write":
            self._write(int(op[1]), list(op[2]))
        elif kind == "heartbeat":
            self._counter(R.PC_HEARTBEAT)
        elif kind == "stop":
            self._counter(R.STOP_REQ)
        elif kind == "reset":
            self._counter(R.RESET_REQ)
        elif kind == "run":
            self.run(int(op[1]), on_scan)
        else:
            raise ValueError(f"unknown operation {op!r}")

    def run(self, scans: int, on_scan: ScanCallback | None = None) -> None:
        """Servo periods one at a time; after each, ``on_scan(tip, newly acknowledged blocks)``."""
        for _ in range(scans):
            ack_before = self._vr(R.ACK_SEQ)
            block = [self._vr(R.CMD_SEQ + i) for i in range(R.CMD_LEN)]
            self.server.advance(1)
            self.scans += 1
            acked = []
            if self._vr(R.ACK_SEQ) != ack_before:
                target = np.array(block[R.CMD_X:R.CMD_Z + 1]) / 1000.0
                acked.append((int(self._vr(R.ACK_SEQ)), int(self._vr(R.ACK_CODE)), target))
            if on_scan is not None:
                on_scan(self.tip(), acked)

    def run_sequence(self, ops: Sequence[tuple], on_scan: ScanCallback | None = None, settle_scans: int = 0) -> None:
        """Apply ``ops`` in order on a fresh controller, then let it run ``settle_scans`` periods."""
        self.reset_controller()
        self.sequences += 1
        for op in ops:
            self.apply(op, on_scan)
        self.run(settle_scans, on_scan)


def random_sequence(rng: np.random.Generator, max_ops: int = 10) -> list[tuple]:
    """Random operations that a hostile master might send (see the module docstring).

    Targets are drawn from a region well beyond the workspace box (and a few
    non-finite values); raw writes hit every offset of the map, the controller's
    own registers included.
    """
    ops: list[tuple] = [("heartbeat",)] if rng.random() < 0.8 else []
    for _ in range(int(rng.integers(1, max_ops + 1))):
        r = rng.random()
        if r < 0.5:
            # mostly around the box, where the arm reaches but the box says no; sometimes anywhere
            xyz = rng.uniform([0, -600, -250], [950, 600, 650])
            if rng.random() < 0.1:
                xyz = rng.uniform([-900, -900, -600], [1200, 900, 1100])
            elif rng.random() < 0.3:        # near the box walls, where a sign or rounding slip shows
                xyz = np.array([rng.choice([150, 800]), rng.choice([-450, 450]), rng.choice([-100, 500])],
                               dtype=float) + rng.normal(0, 2, 3)
            if rng.random() < 0.05:
                xyz[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf, 1e30])
            d = rng.normal(size=3)
            speed = float(rng.choice([rng.uniform(1, 400)] * 8 + [rng.uniform(-10, 0), rng.uniform(400, 700), 1e6]))
            flags = float(rng.choice([0, 1, 0, 1, 2, 3]))
            seq = "next" if rng.random() < 0.85 else ("same" if rng.random() < 0.5 else float(rng.integers(0, 50)))
            ops.append(("block", seq, [*xyz, *d, speed, flags]))
        elif r < 0.62:
            offset = int(rng.integers(0, R.MAP_LEN + 4))
            values = rng.choice([0.0, 1.0, -1.0, 7358.25, 1e9, np.nan], size=int(rng.integers(1, 4)))
            ops.append(("write", offset, [float(v) for v in values]))
        elif r < 0.75:
            ops.append(("heartbeat",))
        elif r < 0.78:
            ops.append(("stop",))
        elif r < 0.82:
            ops.append(("reset",))
        else:
            ops.append(("run", int(rng.integers(1, 60))))
    return ops
