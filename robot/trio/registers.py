"""The VR register map shared by the driver, the Trio BASIC program and the emulator.

All values are VR() globals of the Motion Coordinator, exchanged as 32-bit IEEE
floats (``ETHERNET(2, -1, 7, 1)``). Offsets are relative to ``vr_base``
(default VR(100)); lengths in mm and mm/s on the wire (the controller's
UNITS), converted to m at the driver's boundary.

Integers travel as floats: exact up to 2^24 = 16 777 216, so a sequence number
lasts 16.7 M moves (days of continuous tracing); the driver re-synchronises
from ``ACK_SEQ`` whenever it connects.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Sequence

# command block, PC -> controller, written in ONE FC16 request (CMD_SEQ first, CMD_SEQ_CHECK last)
CMD_SEQ = 0
CMD_X, CMD_Y, CMD_Z = 1, 2, 3
CMD_DX, CMD_DY, CMD_DZ = 4, 5, 6
CMD_SPEED = 7
CMD_FLAGS = 8
CMD_SEQ_CHECK = 9
CMD_LEN = 10

FLAG_BLEND = 1
FLAG_TOOL_DIR = 2

# control, PC -> controller
STOP_REQ = 10
RESET_REQ = 11
PC_HEARTBEAT = 12
WATCHDOG_MS = 13

# status, controller -> PC (read in one FC3 request from STATUS_FIRST)
ACK_SEQ = 20
ACK_CODE = 21
DONE_SEQ = 22
BUFFERED = 23
STATUS = 24
FAULT_CODE = 25
HEARTBEAT = 26
STOP_ACK = 27
RESET_ACK = 28
POS_X, POS_Y, POS_Z = 29, 30, 31
DIR_X, DIR_Y, DIR_Z = 32, 33, 34
JOINT_1 = 35          # 35..39, degrees
BUFFER_DEPTH = 40
PROTOCOL = 41
MAGIC = 42
STATUS_FIRST = ACK_SEQ
STATUS_LEN = MAGIC - ACK_SEQ + 1
MAP_LEN = MAGIC + 1
# VR +20..+42 belong to the controller: a client's write there is refused (the simulator) or
# overwritten on the next scan (weldseam.bas), so no client can fake an ACK or lock out the driver
CONTROLLER_OWNED = range(STATUS_FIRST, MAP_LEN)

# communication watchdog (ms): on from power-up with the default; a PC may set it within the
# range, a value outside it (0 included: it cannot be switched off) is ignored
WATCHDOG_DEFAULT_MS = 500.0
WATCHDOG_MIN_MS = 20.0
WATCHDOG_MAX_MS = 5000.0

PROTOCOL_VERSION = 1.0
MAGIC_VALUE = 7358.25   # exactly representable; lets the driver detect word order and addressing

# ACK_CODE values
ACK_OK = 0
ACK_UNREACHABLE = 1
ACK_FAULTED = 2
ACK_OUTSIDE_BOX = 3      # target outside the controller's own workspace box
ACK_TOO_FAST = 4         # speed above the controller's own tip speed limit
ACK_BAD_VALUE = 5
ACK_NO_HEARTBEAT = 6     # the PC heartbeat did not change within the watchdog time: no motion

# STATUS bits
ST_MOVING = 1
ST_FAULT = 2
ST_STOPPED = 4
ST_RUNNING = 8

# FAULT_CODE values
FAULT_NONE = 0
FAULT_STOP = 1          # stop requested (not an error; reset to continue)
FAULT_MOTION = 2        # MOTION_ERROR / following error / path left the frame's range
FAULT_SPEED = 3         # joint speed limit
FAULT_WATCHDOG = 10     # PC heartbeat stopped changing while the arm moved

FAULT_TEXT = {
    FAULT_STOP: "stop requested",
    FAULT_MOTION: "motion error (axis error, following error or path out of range)",
    FAULT_SPEED: "joint speed limit",
    FAULT_WATCHDOG: "communication watchdog: PC heartbeat lost, arm stopped",
}

ACK_TEXT = {
    ACK_UNREACHABLE: "target unreachable",
    ACK_FAULTED: "controller faulted or stopped",
    ACK_OUTSIDE_BOX: "target outside the controller's workspace box",
    ACK_TOO_FAST: "speed above the controller's tip speed limit",
    ACK_BAD_VALUE: "bad value in the command block",
    ACK_NO_HEARTBEAT: "no PC heartbeat within the watchdog time",
}


@dataclass(frozen=True)
class RegisterMap:
    """Where VR(n) lives among the Modbus holding registers.

    vr_base: first VR of the block (VR(vr_base + offset)).
    stride: holding-register addresses per VR: 2 when VR(n) occupies registers
        2n and 2n+1, 1 when the controller addresses 32-bit registers by VR
        number (then reading VR(n) asks for 2 registers at address n).
    word_order: "little" (low word first) or "big".
    """

    vr_base: int = 100
    stride: int = 2
    word_order: str = "little"

    def address(self, offset: int) -> int:
        return (self.vr_base + offset) * self.stride

    def encode(self, values: Sequence[float]) -> list[int]:
        regs: list[int] = []
        for v in values:
            hi, lo = struct.unpack(">HH", struct.pack(">f", float(v)))
            regs.extend((lo, hi) if self.word_order == "little" else (hi, lo))
        return regs

    def decode(self, registers: Sequence[int]) -> list[float]:
        out = []
        for i in range(0, len(registers) - 1, 2):
            a, b = registers[i], registers[i + 1]
            hi, lo = (b, a) if self.word_order == "little" else (a, b)
            out.append(struct.unpack(">f", struct.pack(">HH", hi, lo))[0])
        return out
