"""Driver for a Trio Motion Coordinator running ``weldseam.bas``, over Modbus TCP.

The PC writes one move at a time into the command block (VR registers, see
:mod:`weldseam.robot.trio.registers`) with a single FC16 request that carries
the sequence number twice, first and last; the BASIC program takes the block
only when both agree and the number is exactly ``ACK_SEQ + 1``, loads the move
(MOVEABS, MERGE for blended moves) and then sets ``ACK_SEQ``. Hence

* a duplicated write (a retransmission, a retry after a lost response) finds
  ``ACK_SEQ`` already at that number and is ignored;
* a lost write leaves ``ACK_SEQ`` behind; the driver writes the same block again
  (same number) after ``ack_timeout`` and the move runs once;
* a torn block (the program scanning mid-write) has disagreeing numbers and
  waits for the next scan;
* after a reconnect the driver continues from the controller's ``ACK_SEQ``, so
  no number is ever reused for a different move and none is executed twice.

A monitor thread bumps ``PC_HEARTBEAT`` every ``heartbeat_s``; the program stops
the arm (fault ``FAULT_WATCHDOG``) when it sees no change for ``watchdog_ms``
while moving, and takes no move without a fresh heartbeat. The watchdog cannot be
switched off: the driver sets it at connect (within the program's range) and reads
back what the program put in force. Every target is checked against the driver's
own workspace box and speed limit before it is sent (the program checks its own). When a request fails the driver marks the link down (every call
raises :class:`ControllerDisconnected`) and reconnects in the background with
exponential backoff; a watchdog fault stays until ``reset()``, so motion never
resumes by itself.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from weldseam.robot.controller import (
    Controller,
    ControllerDisconnected,
    ControllerFault,
    ControllerState,
    ReachabilityError,
)
from weldseam.robot.trio import registers as R
from weldseam.robot.workspace import DEFAULT_WORKSPACE, Workspace

__all__ = ["TrioModbusController"]

log = logging.getLogger(__name__)


class _LinkError(Exception):
    pass


class TrioModbusController(Controller):
    """:class:`Controller` for a Trio Motion Coordinator (or ``weldseam controller-sim --modbus``).

    host, port: the controller's Modbus TCP server (port 502 on a real controller).
    vr_base: first VR of the register map (must match ``weldseam.bas``).
    stride, word_order: register addressing of 32-bit values; "auto" probes the
        program's magic value (stride 2 then 1; little then big word order).
    timeout: per Modbus request, s. ack_timeout: wait for ACK_SEQ before the
        block is written again, s; write_retries: how often.
    heartbeat_s: PC heartbeat / status poll period; watchdog_ms: the program's
        communication watchdog (written to the controller on connect).
    reconnect: reconnect in the background after a link failure;
        backoff: (first, longest) delay between attempts, s.
    workspace_lo, workspace_hi (m), max_speed (m/s): the box and tip speed every
        target must respect; a target outside is refused here, before it is sent.
    probe_s: how long the layout probe keeps reading the magic value (the program
        rewrites it every scan, so a value a client wrote there is gone by then).
    """

    rate_hz = 250.0
    n_joints = 5

    def __init__(self, host: str, port: int = 502, *, vr_base: int = 100, stride: int | str = "auto",
                 word_order: str = "auto", timeout: float = 0.5, ack_timeout: float = 0.25,
                 write_retries: int = 4, heartbeat_s: float = 0.05, watchdog_ms: float = 500.0,
                 reconnect: bool = True, backoff: tuple[float, float] = (0.05, 2.0), device_id: int = 1,
                 workspace_lo=DEFAULT_WORKSPACE.lo, workspace_hi=DEFAULT_WORKSPACE.hi,
                 max_speed: float = DEFAULT_WORKSPACE.max_speed, probe_s: float = 0.2):
        if not (R.WATCHDOG_MIN_MS <= float(watchdog_ms) <= R.WATCHDOG_MAX_MS):
            raise ValueError(f"watchdog_ms must be {R.WATCHDOG_MIN_MS:g}..{R.WATCHDOG_MAX_MS:g} "
                             f"(the controller's watchdog cannot be switched off), got {watchdog_ms!r}")
        if not float(heartbeat_s) * 1000.0 < float(watchdog_ms) / 2:
            raise ValueError(f"heartbeat_s ({heartbeat_s} s) must be under half of watchdog_ms ({watchdog_ms} ms)")
        self.workspace = Workspace(tuple(workspace_lo), tuple(workspace_hi), float(max_speed))
        self.probe_s = float(probe_s)
        self.host, self.port = host, int(port)
        self.vr_base = int(vr_base)
        self._stride_opt, self._order_opt = stride, word_order
        self.map = R.RegisterMap(self.vr_base, 2 if stride == "auto" else int(stride),
                                 "little" if word_order == "auto" else word_order)
        self.timeout = float(timeout)
        self.ack_timeout = float(ack_timeout)
        self.write_retries = int(write_retries)
        self.heartbeat_s = float(heartbeat_s)
        self.watchdog_ms = float(watchdog_ms)
        self.deadline_s = self.watchdog_ms / 1000.0
        self.reconnect_enabled = bool(reconnect)
        self.backoff = backoff
        self.device_id = int(device_id)
        self.buffer_depth = 8
        self._client = None
        self._io = threading.Lock()            # one Modbus transaction at a time
        self._cmd = threading.Lock()           # one move handshake at a time
        self._link_up = False
        self._closing = False
        self._opened = False
        self._monitor: threading.Thread | None = None
        self._wake = threading.Event()
        self._next_seq = 1
        self._stop_counter = 0.0
        self._reset_counter = 0.0
        self._heartbeat = 0.0
        self._last_state: ControllerState | None = None
        self.last_error: str | None = None
        # counters an integrator (and the tests) can look at
        self.reconnects = 0
        self.rewrites = 0
        self.disconnects = 0

    # ------------------------------------------------------------------ link
    def _new_client(self):
        from pymodbus.client import ModbusTcpClient

        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        return ModbusTcpClient(self.host, port=self.port, timeout=self.timeout, retries=1,
                               reconnect_delay=0.0, reconnect_delay_max=0.0)

    def _read(self, offset: int, n: int) -> list[float]:
        from pymodbus.exceptions import ModbusException

        with self._io:
            client = self._client
            if client is None:
                raise _LinkError("not connected")
            try:
                rr = client.read_holding_registers(self.map.address(offset), count=2 * n,
                                                   device_id=self.device_id)
            except (ModbusException, OSError, AttributeError) as exc:
                raise _LinkError(f"read failed: {exc}") from None
        if rr.isError() or len(rr.registers) < 2 * n:
            raise _LinkError(f"read of VR({self.vr_base + offset}) answered {rr}")
        return self.map.decode(rr.registers[:2 * n])

    def _write(self, offset: int, values) -> None:
        from pymodbus.exceptions import ModbusException

        with self._io:
            client = self._client
            if client is None:
                raise _LinkError("not connected")
            try:
                rr = client.write_registers(self.map.address(offset), self.map.encode(values),
                                            device_id=self.device_id)
            except (ModbusException, OSError, AttributeError) as exc:
                raise _LinkError(f"write failed: {exc}") from None
        if rr.isError():
            raise _LinkError(f"write of VR({self.vr_base + offset}) answered {rr}")

    def _open_link(self) -> None:
        """Connect, find the register layout, re-synchronise counters. Raises _LinkError."""
        client = self._new_client()
        if not client.connect():
            client.close()
            raise _LinkError(f"no Modbus TCP server at {self.host}:{self.port}")
        with self._io:
            self._client = client
        self._probe_layout()
        s = self._read(R.STATUS_FIRST, R.STATUS_LEN)
        ack = int(s[R.ACK_SEQ - R.STATUS_FIRST])
        self._next_seq = ack + 1                       # never reuse a number the controller has seen
        self._stop_counter = s[R.STOP_ACK - R.STATUS_FIRST]
        self._reset_counter = s[R.RESET_ACK - R.STATUS_FIRST]
        depth = int(s[R.BUFFER_DEPTH - R.STATUS_FIRST])
        if depth > 0:
            self.buffer_depth = depth
        ctrl = self._read(R.STOP_REQ, 4)
        self._stop_counter = max(self._stop_counter, ctrl[0])
        self._reset_counter = max(self._reset_counter, ctrl[1])
        self._heartbeat = (ctrl[2] + 1) % (1 << 24)
        self._write(R.WATCHDOG_MS, [self.watchdog_ms])
        self._write(R.PC_HEARTBEAT, [self._heartbeat])      # the program takes no move before a heartbeat
        until = time.monotonic() + self.probe_s
        while (in_force := self._read(R.WATCHDOG_MS, 1)[0]) != self.watchdog_ms:
            if time.monotonic() > until:
                log.warning("controller keeps its watchdog at %.0f ms (asked for %.0f ms)",
                            in_force, self.watchdog_ms)
                break
            time.sleep(1.0 / self.rate_hz)
        self._link_up = True

    def _probe_layout(self) -> None:
        strides = [2, 1] if self._stride_opt == "auto" else [int(self._stride_opt)]
        orders = ["little", "big"] if self._order_opt == "auto" else [self._order_opt]
        until = time.monotonic() + self.probe_s
        while True:
            for stride in strides:
                for order in orders:
                    self.map = R.RegisterMap(self.vr_base, stride, order)
                    try:
                        magic = self._read(R.MAGIC, 1)[0]
                    except _LinkError:
                        break                             # this stride's address is not served
                    if magic == R.MAGIC_VALUE:
                        return
            # the program rewrites MAGIC every scan: a stale value (a client's write, a restart
            # in progress) is gone a few scans later, so look again before giving up
            if time.monotonic() >= until:
                break
            time.sleep(0.02)
        raise _LinkError(f"no weldseam.bas program answers at VR({self.vr_base}) on {self.host}:{self.port} "
                         "(is the program running, ETHERNET float mode set, vr_base right?)")

    def _drop_link(self, exc: BaseException) -> None:
        if self._link_up and not self._closing:
            self.disconnects += 1
            log.warning("controller link down: %s", exc)
        self._link_up = False
        self.last_error = str(exc)
        with self._io:
            client, self._client = self._client, None
        if client is not None:
            try:
                client.close()
            except Exception:  # pragma: no cover - closing a dead socket
                pass
        self._wake.set()

    def _require_link(self) -> None:
        if not self._opened:
            raise ControllerDisconnected("not connected (call connect())")
        if not self._link_up:
            raise ControllerDisconnected(f"link to {self.host}:{self.port} down: {self.last_error}")

    def _monitor_loop(self) -> None:
        delay = self.backoff[0]
        while not self._closing:
            if self._link_up:
                try:
                    self._heartbeat = (self._heartbeat + 1) % (1 << 24)
                    self._write(R.PC_HEARTBEAT, [self._heartbeat])
                    self._last_state = self._read_state()
                    delay = self.backoff[0]
                except _LinkError as exc:
                    self._drop_link(exc)
                    continue
                self._wake.wait(self.heartbeat_s)
                self._wake.clear()
            elif self.reconnect_enabled:
                try:
                    self._open_link()
                    self.reconnects += 1
                    log.warning("controller link restored (%s:%d)", self.host, self.port)
                    continue
                except _LinkError as exc:
                    self._drop_link(exc)
                    self._wake.clear()
                time.sleep(delay)
                delay = min(self.backoff[1], delay * 2.0)
            else:
                self._wake.wait(0.1)
                self._wake.clear()

    # ------------------------------------------------------------ lifecycle
    def connect(self) -> None:
        if self._opened:
            return
        try:
            self._open_link()
        except _LinkError as exc:
            self._drop_link(exc)
            raise ControllerDisconnected(str(exc)) from None
        self._opened = True
        self._closing = False
        self._monitor = threading.Thread(target=self._monitor_loop, name="trio-modbus-monitor", daemon=True)
        self._monitor.start()

    def close(self) -> None:
        if not self._opened:
            return
        if self._link_up:
            try:
                self.stop()
            except ControllerDisconnected:
                pass
        self._closing = True
        self._wake.set()
        if self._monitor is not None:
            self._monitor.join(timeout=5.0)
        self._opened = False
        self._drop_link(ConnectionAbortedError("closed"))

    @property
    def connected(self) -> bool:
        return self._opened and self._link_up

    # ---------------------------------------------------------------- state
    def _read_state(self) -> ControllerState:
        s = self._read(R.STATUS_FIRST, R.STATUS_LEN)

        def v(off: int) -> float:
            return s[off - R.STATUS_FIRST]

        status = int(v(R.STATUS))
        code = int(v(R.FAULT_CODE))
        fault = None
        if status & (R.ST_FAULT | R.ST_STOPPED):
            fault = R.FAULT_TEXT.get(code, f"controller fault code {code}")
        pos = np.array([v(R.POS_X), v(R.POS_Y), v(R.POS_Z)]) / 1000.0
        d = np.array([v(R.DIR_X), v(R.DIR_Y), v(R.DIR_Z)])
        n = float(np.linalg.norm(d))
        d = d / n if n > 0 else d
        joints = np.radians([v(R.JOINT_1 + i) for i in range(5)])
        return ControllerState(position=pos, tool_dir=d, joints=joints, moving=bool(status & R.ST_MOVING),
                               fault=fault, seq_done=int(v(R.DONE_SEQ)), seq_accepted=int(v(R.ACK_SEQ)),
                               buffered=int(v(R.BUFFERED)), stamp=time.time_ns(), connected=True,
                               extra={"fault_code": code, "heartbeat": int(v(R.HEARTBEAT))})

    def state(self) -> ControllerState:
        self._require_link()
        try:
            st = self._read_state()
        except _LinkError as exc:
            self._drop_link(exc)
            raise ControllerDisconnected(str(exc)) from None
        self._last_state = st
        return st

    def last_known_state(self) -> ControllerState | None:
        """The last state read (also while the link is down), marked ``connected=False`` then."""
        st = self._last_state
        if st is not None and not self.connected:
            st = ControllerState(**{**st.__dict__, "connected": False})
        return st

    # --------------------------------------------------------------- motion
    def move_to(self, position, tool_dir=None, speed: float = 0.01, *, blend: bool = False,
                timeout: float | None = None) -> int:
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"target position is not finite: {p}")
        # The simulated controller's submit() makes the same two checks, position first:
        # each refuses in its own words (": not sent" here, before any register is
        # written), and which error a target that fails both raises is each one's own.
        why = self.workspace.too_fast(speed)
        if why:
            raise ValueError(f"{why}: not sent")
        why = self.workspace.outside(p)
        if why:
            raise ReachabilityError(f"{why}: not sent")
        flags = R.FLAG_BLEND if blend else 0
        d = np.zeros(3)
        if tool_dir is not None:
            d = np.asarray(tool_dir, dtype=np.float64).reshape(3)
            d = d / np.linalg.norm(d)
            flags |= R.FLAG_TOOL_DIR
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cmd:
            self._require_link()
            try:
                st = self._read_state()
                while st.buffered >= self.buffer_depth and not st.fault:
                    if deadline is not None and time.monotonic() >= deadline:
                        raise TimeoutError("controller motion buffer full")
                    time.sleep(1.0 / self.rate_hz)
                    st = self._read_state()
                if st.fault:
                    raise ControllerFault(st.fault, int(st.extra.get("fault_code", 0)))
                seq = self._next_seq
                block = [seq, *(p * 1000.0), *d, speed * 1000.0, flags, seq]
                return self._handshake(seq, block)
            except _LinkError as exc:
                self._drop_link(exc)
                raise ControllerDisconnected(str(exc)) from None

    def _handshake(self, seq: int, block: list[float]) -> int:
        for attempt in range(self.write_retries + 1):
            if attempt:
                self.rewrites += 1
            self._write(R.CMD_SEQ, block)
            until = time.monotonic() + self.ack_timeout
            while True:
                ack_seq, ack_code = self._read(R.ACK_SEQ, 2)
                if ack_seq >= seq:
                    if ack_seq > seq:
                        raise _LinkError(f"controller acknowledged {ack_seq:.0f} for move {seq}: "
                                         "another master is commanding it")
                    self._next_seq = seq + 1
                    code = int(ack_code)
                    if code == R.ACK_OK:
                        return seq
                    where = np.round(np.array(block[1:4]) / 1000, 4).tolist()
                    if code in (R.ACK_UNREACHABLE, R.ACK_OUTSIDE_BOX):
                        raise ReachabilityError(f"controller refused move {seq} to {where}: {R.ACK_TEXT[code]}")
                    if code == R.ACK_NO_HEARTBEAT:
                        raise ControllerFault(f"controller refused move {seq}: {R.ACK_TEXT[code]}")
                    if code == R.ACK_FAULTED:
                        st = self._read_state()
                        raise ControllerFault(st.fault or R.ACK_TEXT[code])
                    raise ValueError(R.ACK_TEXT.get(code, f"controller rejected move {seq} (code {code})"))
                if time.monotonic() >= until:
                    break
                time.sleep(0.5 / self.rate_hz)
        raise _LinkError(f"controller did not acknowledge move {seq} after {self.write_retries + 1} writes")

    def stop(self) -> None:
        """Ask the program to stop (it decelerates, flushes the buffer, refuses moves until reset)."""
        self._require_link()
        self._stop_counter += 1
        try:
            self._write(R.STOP_REQ, [self._stop_counter])
        except _LinkError as exc:
            self._drop_link(exc)
            raise ControllerDisconnected(f"stop not delivered ({exc}); the controller's watchdog stops the arm") from None

    def reset(self, timeout: float = 2.0) -> None:
        self._require_link()
        self._reset_counter += 1
        try:
            self._write(R.RESET_REQ, [self._reset_counter])
            until = time.monotonic() + timeout
            while self._read(R.RESET_ACK, 1)[0] != self._reset_counter:
                if time.monotonic() > until:
                    raise ControllerFault("controller did not acknowledge the reset")
                time.sleep(1.0 / self.rate_hz)
        except _LinkError as exc:
            self._drop_link(exc)
            raise ControllerDisconnected(str(exc)) from None
