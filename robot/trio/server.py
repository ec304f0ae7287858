"""A Modbus TCP server that behaves like a Trio controller running ``weldseam.bas``.

The simulated arm (:class:`weldseam.robot.sim.SimArm`) sits behind the same VR
register map as the real controller. :class:`TrioProgram` does, scan by scan,
what the BASIC program does (see ``weldseam.bas`` beside this file): take a
command block when its two sequence fields agree and it is exactly the next
sequence number, load the move (MOVEABS with MERGE), acknowledge, publish
position and status, honour stop/reset requests and stop the arm when the PC's
heartbeat stops changing. pymodbus's server answers the Modbus TCP requests,
so the driver is tested against a real Modbus stack.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time

import numpy as np

from weldseam.robot.controller import ControllerFault, ReachabilityError
from weldseam.robot.sim import SimArm
from weldseam.robot.trio import registers as R
from weldseam.robot.workspace import DEFAULT_WORKSPACE, Workspace

__all__ = ["TrioProgram", "TrioSimServer"]

log = logging.getLogger(__name__)


class TrioProgram:
    """The BASIC program's logic over a VR bank (``list[float]`` indexed by VR number).

    ``scan()`` is one pass of the program's main loop; the caller steps the arm.
    Like ``weldseam.bas``, the program keeps what it owns (acknowledgements, request
    counters, the magic value) in its own variables and rewrites those VRs on every
    scan, so a client that writes them changes nothing; and it holds its own
    workspace box and speed limit (``workspace``, default the arm's), never the PC's.
    """

    def __init__(self, arm: SimArm, vr: list[float], vr_base: int = 100, workspace: Workspace | None = None):
        self.arm = arm
        self.vr = vr
        self.base = vr_base
        self.workspace = workspace or arm.workspace or DEFAULT_WORKSPACE
        self.executed: list[int] = []        # seqs loaded into the motion buffer, in order
        self.rejected: list[int] = []
        self.ack_seq = 0
        self.ack_code = 0
        self.loop_count = 0
        self.stop_ack = self._get(R.STOP_REQ)
        self.reset_ack = self._get(R.RESET_REQ)
        self.watchdog_ms = R.WATCHDOG_DEFAULT_MS
        self._last_pc_heartbeat = self._get(R.PC_HEARTBEAT)
        self._last_heartbeat_t = -math.inf   # no heartbeat seen yet: no motion until one arrives
        self._set(R.WATCHDOG_MS, self.watchdog_ms)
        self.publish()

    def _get(self, off: int) -> float:
        return self.vr[self.base + off]

    def _set(self, off: int, value: float) -> None:
        self.vr[self.base + off] = float(value)

    def heartbeat_fresh(self) -> bool:
        return (self.arm.t - self._last_heartbeat_t) * 1000.0 <= self.watchdog_ms

    def scan(self) -> None:
        arm = self.arm
        self.loop_count = (self.loop_count + 1) % (1 << 24)
        # stop and reset requests: counters, acted on once per change
        if self._get(R.STOP_REQ) != self.stop_ack:
            arm.stop()
            self.stop_ack = self._get(R.STOP_REQ)
        if self._get(R.RESET_REQ) != self.reset_ack:
            arm.reset()
            self.reset_ack = self._get(R.RESET_REQ)
        # the PC may tune the watchdog within its range; 0 (off) or anything outside is ignored
        wd = self._get(R.WATCHDOG_MS)
        if math.isfinite(wd) and R.WATCHDOG_MIN_MS <= wd <= R.WATCHDOG_MAX_MS:
            self.watchdog_ms = wd
        # communication watchdog: the PC bumps PC_HEARTBEAT; no change for WATCHDOG_MS while moving -> stop
        hb = self._get(R.PC_HEARTBEAT)
        if hb != self._last_pc_heartbeat:
            self._last_pc_heartbeat = hb
            self._last_heartbeat_t = arm.t
        if arm.planner.moving and arm.fault is None and not self.heartbeat_fresh():
            arm.stop(R.FAULT_TEXT[R.FAULT_WATCHDOG], R.FAULT_WATCHDOG)
        # command block
        seq = self._get(R.CMD_SEQ)
        if seq == self._get(R.CMD_SEQ_CHECK) and seq == self.ack_seq + 1:
            if arm.fault is None and arm.planner.buffered >= arm.buffer_depth:
                pass                       # no room: leave it unacknowledged until a move finishes
            else:
                self._take(int(seq))
        self.publish()

    def _take(self, seq: int) -> None:
        arm = self.arm
        g = self._get
        flags = int(g(R.CMD_FLAGS)) if math.isfinite(g(R.CMD_FLAGS)) else 0
        pos = np.array([g(R.CMD_X), g(R.CMD_Y), g(R.CMD_Z)]) / 1000.0
        direction = np.array([g(R.CMD_DX), g(R.CMD_DY), g(R.CMD_DZ)]) if flags & R.FLAG_TOOL_DIR else None
        speed = g(R.CMD_SPEED) / 1000.0
        code = R.ACK_OK
        if arm.fault is not None:
            code = R.ACK_FAULTED
        elif (not np.all(np.isfinite(pos)) or not (speed > 0 and math.isfinite(speed))
              or (direction is not None and not (np.all(np.isfinite(direction))
                                                  and np.linalg.norm(direction) > 0.5))):
            code = R.ACK_BAD_VALUE
        elif not self.heartbeat_fresh():
            code = R.ACK_NO_HEARTBEAT
        elif self.workspace.outside(pos):
            code = R.ACK_OUTSIDE_BOX
        elif self.workspace.too_fast(speed):
            code = R.ACK_TOO_FAST
        else:
            try:
                arm.submit(seq, pos, direction, speed, bool(flags & R.FLAG_BLEND))
            except ReachabilityError:
                code = R.ACK_UNREACHABLE
            except ControllerFault:
                code = R.ACK_FAULTED
            except ValueError:
                code = R.ACK_BAD_VALUE
        (self.executed if code == R.ACK_OK else self.rejected).append(seq)
        self.ack_code = code
        self.ack_seq = seq

    def publish(self) -> None:
        arm = self.arm
        q = arm.joints
        p, d = arm.arm.forward(q)
        status = R.ST_RUNNING
        if arm.planner.moving:
            status |= R.ST_MOVING
        if arm.fault is not None:
            status |= R.ST_STOPPED if arm.fault_code == R.FAULT_STOP else R.ST_FAULT
        # everything the controller owns, every scan: a client's write there never sticks
        self._set(R.ACK_CODE, self.ack_code)
        self._set(R.ACK_SEQ, self.ack_seq)
        self._set(R.HEARTBEAT, self.loop_count)
        self._set(R.STOP_ACK, self.stop_ack)
        self._set(R.RESET_ACK, self.reset_ack)
        self._set(R.BUFFER_DEPTH, arm.buffer_depth)
        self._set(R.PROTOCOL, R.PROTOCOL_VERSION)
        self._set(R.MAGIC, R.MAGIC_VALUE)
        self._set(R.WATCHDOG_MS, self.watchdog_ms)   # what is in force, so the PC can read it back
        self._set(R.DONE_SEQ, arm.planner.seq_done)
        self._set(R.BUFFERED, arm.planner.buffered)
        self._set(R.STATUS, status)
        self._set(R.FAULT_CODE, arm.fault_code if arm.fault is not None else 0)
        for i, v in enumerate(p * 1000.0):
            self._set(R.POS_X + i, v)
        for i, v in enumerate(d):
            self._set(R.DIR_X + i, v)
        for i, v in enumerate(np.degrees(q)):
            self._set(R.JOINT_1 + i, v)


class TrioSimServer:
    """The simulated arm + emulated program, served over Modbus TCP on ``host:port``.

    ``lose_command_writes``: the next N writes that touch the command block are
    answered as successful but not stored (a lost write, for tests).
    ``clock``: "realtime" (the program scans at the servo rate on its own thread) or
    "virtual" (nothing moves until :meth:`advance`; the Modbus side is served all the same).
    A write that touches the registers the controller owns (VR +20..+42) is refused
    whole with Modbus exception 2 (illegal data address) and counted in ``writes_refused``.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 5020, arm: SimArm | None = None,
                 regmap: R.RegisterMap = R.RegisterMap(), clock: str = "realtime", **sim_options):
        if clock not in ("realtime", "virtual"):
            raise ValueError(f"clock must be realtime or virtual, not {clock!r}")
        self.host, self.port = host, int(port)
        self.regmap = regmap
        self.clock = clock
        self.arm = arm or SimArm(**sim_options)
        self.vr = [0.0] * (regmap.vr_base + R.MAP_LEN + 8)
        self.program = TrioProgram(self.arm, self.vr, regmap.vr_base)
        self.lock = threading.Lock()
        self.lose_command_writes = 0
        self.writes_lost = 0
        self.writes_refused = 0
        self.requests = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._threads: list[threading.Thread] = []
        self._running = False
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # -- Modbus side -------------------------------------------------------
    async def _action(self, function_code, start_address, address, count, registers, set_values):
        from pymodbus.constants import ExcCodes

        m = self.regmap
        if m.stride == 2 and address % 2:
            return ExcCodes.ILLEGAL_ADDRESS          # would start in the middle of a float
        first_vr = address // m.stride
        n_vr = (count + 1) // 2
        if first_vr + n_vr > len(self.vr):
            return ExcCodes.ILLEGAL_ADDRESS
        with self.lock:
            self.requests += 1
            if set_values is not None:
                values = m.decode(list(set_values))
                owned_lo, owned_hi = m.vr_base + R.CONTROLLER_OWNED.start, m.vr_base + R.CONTROLLER_OWNED.stop
                if first_vr < owned_hi and first_vr + n_vr > owned_lo:
                    self.writes_refused += 1
                    return ExcCodes.ILLEGAL_ADDRESS
                cmd_lo, cmd_hi = m.vr_base + R.CMD_SEQ, m.vr_base + R.CMD_SEQ_CHECK
                if first_vr <= cmd_hi and first_vr + len(values) > cmd_lo and self.lose_command_writes > 0:
                    self.lose_command_writes -= 1
                    self.writes_lost += 1
                    return None
                for i, v in enumerate(values):
                    self.vr[first_vr + i] = v
            else:
                regs = m.encode(self.vr[first_vr:first_vr + n_vr])[:count]
                off = address - start_address
                registers[off:off + count] = regs
        return None

    def _serve(self) -> None:
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator import DataType, SimData, SimDevice

        logging.getLogger("pymodbus").setLevel(logging.ERROR)
        n_regs = len(self.vr) * 2 + 2
        device = SimDevice(id=0, simdata=[SimData(0, count=n_regs, datatype=DataType.REGISTERS)],
                           action=self._action)

        async def main():
            self._server = ModbusTcpServer(device, address=(self.host, self.port))
            self._loop = asyncio.get_running_loop()
            await self._server.serve_forever(background=True)
            self._ready.set()
            while self._running:
                await asyncio.sleep(0.05)
            await self._server.shutdown()

        try:
            asyncio.run(main())
        except BaseException as exc:  # reported by start()
            self._error = exc
            self._ready.set()

    # -- program side ------------------------------------------------------
    def _scan_loop(self) -> None:
        dt = self.arm.dt
        next_t = time.monotonic()
        while self._running:
            with self.lock:
                self.program.scan()
                self.arm.step()
            next_t += dt
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                next_t = time.monotonic()

    def advance(self, scans: int = 1) -> None:
        """Run the program and the arm for ``scans`` servo periods (virtual clock only)."""
        if self.clock != "virtual":
            raise RuntimeError("advance() is for the virtual clock; the real-time one runs by itself")
        with self.lock:
            for _ in range(int(scans)):
                self.program.scan()
                self.arm.step()

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> "TrioSimServer":
        self._running = True
        loops = [(self._serve, "trio-sim-modbus")]
        if self.clock == "realtime":
            loops.append((self._scan_loop, "trio-sim-program"))
        for target, name in loops:
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        if not self._ready.wait(10.0) or self._error is not None:
            self.stop()
            raise OSError(f"could not serve Modbus TCP on {self.host}:{self.port}: {self._error}")
        return self

    def stop(self) -> None:
        self._running = False
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
