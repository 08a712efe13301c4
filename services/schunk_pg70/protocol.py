"""Schunk PG70 over CAN: the Schunk Motion Protocol (SMP) frames. Pure codec, no I/O.

Sources (public; docs/hardware.md has the details): Schunk's "Motion Control" SMP manual
and the open ROS driver ``ipa320/schunk_gripper_egl90`` (``egl90_can_node.h`` /
``ipa325_egl90_can.cpp``), which speaks the same protocol to a Schunk module.

Framing on CAN (11-bit identifiers, module id M, 1..255):

* master -> module on ``0x500 + M``, module -> master on ``0x700 + M`` (errors may also
  come on ``0x300 + M``);
* data[0] = D-Len: the bytes that follow in this message (command byte + parameters),
  data[1] = command, data[2:] = parameters; floats are IEEE-754 little endian, the
  position in mm, the speed in mm/s, the current in A;
* a message of more than 7 bytes (D-Len > 7) is fragmented: the first frame is
  ``[D-Len, 0x84, cmd, 5 bytes]``, then ``[rest, 0x85, 6 bytes]`` ... and the last
  ``[rest, 0x86, <= 6 bytes]``, where ``rest`` counts the bytes still to come from this
  frame on;
* an accepted command is answered ``[3, cmd, 'O', 'K']``; a refused one, and any error
  the module runs into, is reported ``[2, 0x88, code]``; the end of a motion comes
  unasked: ``[5, 0x94, pos]`` (position reached) or ``[5, 0x93, pos]`` (blocked);
* GET_STATE (0x95) is answered with 14 bytes, fragmented: position, speed, current
  (three floats), the status byte and the error code.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum, IntFlag
from typing import NamedTuple

from services.schunk_pg70.exceptions import MalformedFrame

COMMAND_BASE = 0x500  # master -> module
REPLY_BASE = 0x700  # module -> master
ERROR_BASE = 0x300  # module -> master, errors and warnings

FRAG_START, FRAG_MIDDLE, FRAG_END = 0x84, 0x85, 0x86
OK_BYTES = b"OK"  # 0x4F 0x4B
MAX_MESSAGE = 64  # bytes; no SMP message of this bridge is longer (guards a broken D-Len)

PG70_STROKE_MM = 68.0  # opening between the fingers, mm (shared.robot.GRIPPER_MAX_OPENING)
PG70_MAX_CURRENT_A = 5.0  # the bridge refuses a grip current above this (PG70 data sheet: ~ 3.5 A nominal)


class Cmd(IntEnum):
    CMD_ERROR = 0x88
    CMD_INFO = 0x8A
    CMD_ACK = 0x8B
    CMD_STOP = 0x91
    CMD_REFERENCE = 0x92
    CMD_MOVE_BLOCKED = 0x93
    CMD_POS_REACHED = 0x94
    GET_STATE = 0x95
    MOVE_POS = 0xB0
    MOVE_VEL = 0xB5
    MOVE_GRIP = 0xB7


class Status(IntFlag):
    """The status byte of GET_STATE (bit order as in the ipa320 driver's decoding)."""

    REFERENCED = 0x01
    MOVING = 0x02
    PROG_MODE = 0x04
    WARNING = 0x08
    ERROR = 0x10
    BRAKE = 0x20
    MOVE_END = 0x40
    POS_REACHED = 0x80


# Error codes the emulator raises and the bridge names in its log; any other non-zero code is
# reported raw (hex). Names after the SMP manual's table: **check them on the device**.
ERROR_NAMES = {
    0x03: "not referenced",
    0x1E: "wrong parameter",
    0xD9: "emergency stop",
    0xDE: "over current",
}
NOT_REFERENCED = 0x03
WRONG_PARAMETER = 0x1E


def command_id(module: int) -> int:
    return COMMAND_BASE + module


def reply_id(module: int) -> int:
    return REPLY_BASE + module


def error_id(module: int) -> int:
    return ERROR_BASE + module


class Message(NamedTuple):
    """One SMP message: the command byte and its parameter bytes."""

    cmd: int
    params: bytes


def encode_message(cmd: int, params: bytes = b"") -> list[bytes]:
    """The CAN data fields (one or more frames) that carry ``cmd`` + ``params``."""
    if cmd in (FRAG_START, FRAG_MIDDLE, FRAG_END):
        raise MalformedFrame(f"0x{cmd:02X} is a fragment marker, not a command")
    body = bytes([cmd]) + bytes(params)
    if len(body) > MAX_MESSAGE:
        raise MalformedFrame(f"SMP message of {len(body)} bytes is longer than {MAX_MESSAGE}")
    if len(body) <= 7:
        return [bytes([len(body)]) + body]
    frames = [bytes([len(body), FRAG_START]) + body[:6]]
    rest = body[6:]
    while rest:
        chunk, rest = rest[:6], rest[6:]
        frames.append(bytes([len(chunk) + len(rest), FRAG_END if not rest else FRAG_MIDDLE]) + chunk)
    return frames


class Defragmenter:
    """Joins the frames of one module's identifier into messages. Raises MalformedFrame."""

    def __init__(self) -> None:
        self._buf: bytearray | None = None
        self._expect = 0

    def feed(self, data: bytes) -> Message | None:
        """One frame's data; the complete message, or None while a fragmented one is open."""
        if len(data) < 2:
            raise MalformedFrame(f"frame of {len(data)} bytes: no D-Len and command")
        dlen, kind = data[0], data[1]
        if kind in (FRAG_START, FRAG_MIDDLE, FRAG_END):
            return self._fragment(dlen, kind, bytes(data[2:]))
        if self._buf is not None:
            self._buf = None
            raise MalformedFrame("a fragmented message was cut short by a new message")
        if dlen < 1 or dlen != len(data) - 1:
            raise MalformedFrame(f"D-Len {dlen} but {len(data) - 1} bytes follow")
        return Message(kind, bytes(data[2:]))

    def _fragment(self, dlen: int, kind: int, chunk: bytes) -> Message | None:
        if kind == FRAG_START:
            if self._buf is not None:
                self._buf = None
                raise MalformedFrame("a new fragmented message started before the last one ended")
            if not 7 < dlen <= MAX_MESSAGE or len(chunk) != 6:
                raise MalformedFrame(f"first fragment: D-Len {dlen} with {len(chunk)} bytes")
            self._buf = bytearray(chunk)
            self._expect = dlen - 6
            return None
        if self._buf is None:
            raise MalformedFrame("a continuation fragment without a first one")
        if dlen != self._expect or len(chunk) > dlen or not chunk:
            self._buf = None
            raise MalformedFrame(f"fragment says {dlen} bytes to come, {self._expect} expected")
        if kind == FRAG_MIDDLE and (len(chunk) != 6 or dlen <= 6):
            self._buf = None
            raise MalformedFrame("a middle fragment must carry 6 bytes and leave some for the end")
        if kind == FRAG_END and len(chunk) != dlen:
            self._buf = None
            raise MalformedFrame(f"last fragment carries {len(chunk)} bytes, {dlen} announced")
        self._buf.extend(chunk)
        self._expect = dlen - len(chunk)
        if kind == FRAG_MIDDLE:
            return None
        body, self._buf = bytes(self._buf), None
        return Message(body[0], body[1:])


# --- requests (master -> module) -------------------------------------------------------
def f32(value: float) -> bytes:
    return struct.pack("<f", float(value))


def reference() -> list[bytes]:
    return encode_message(Cmd.CMD_REFERENCE)


def acknowledge() -> list[bytes]:
    return encode_message(Cmd.CMD_ACK)


def stop() -> list[bytes]:
    return encode_message(Cmd.CMD_STOP)


def get_state() -> list[bytes]:
    return encode_message(Cmd.GET_STATE)


def move_pos(position_mm: float) -> list[bytes]:
    return encode_message(Cmd.MOVE_POS, f32(position_mm))


def move_grip(current_a: float) -> list[bytes]:
    """Close with the current limit (A): the fingers move until they are blocked or closed."""
    return encode_message(Cmd.MOVE_GRIP, f32(current_a))


# --- replies (module -> master) ----------------------------------------------------------
class Ok(NamedTuple):
    cmd: int


class ErrorReport(NamedTuple):
    code: int


class MotionEnd(NamedTuple):
    """CMD_POS_REACHED or CMD_MOVE_BLOCKED, with the position (mm) where the fingers stopped."""

    blocked: bool
    position_mm: float


class State(NamedTuple):
    position_mm: float
    speed_mm_s: float
    current_a: float
    status: Status
    error_code: int

    @property
    def referenced(self) -> bool:
        return bool(self.status & Status.REFERENCED)

    @property
    def moving(self) -> bool:
        return bool(self.status & Status.MOVING)

    @property
    def error(self) -> bool:
        return bool(self.status & Status.ERROR) or self.error_code != 0


Reply = Ok | ErrorReport | MotionEnd | State


def encode_ok(cmd: int) -> list[bytes]:
    return encode_message(cmd, OK_BYTES)


def encode_error(code: int) -> list[bytes]:
    return encode_message(Cmd.CMD_ERROR, bytes([code & 0xFF]))


def encode_motion_end(blocked: bool, position_mm: float) -> list[bytes]:
    return encode_message(Cmd.CMD_MOVE_BLOCKED if blocked else Cmd.CMD_POS_REACHED, f32(position_mm))


def encode_state(state: State) -> list[bytes]:
    params = struct.pack("<fffBB", state.position_mm, state.speed_mm_s, state.current_a, int(state.status),
                         state.error_code & 0xFF)
    return encode_message(Cmd.GET_STATE, params)


def decode_reply(msg: Message) -> Reply:
    """A module message as a typed reply. Raises MalformedFrame for anything else."""
    cmd, params = msg.cmd, msg.params
    if cmd == Cmd.CMD_ERROR:
        if len(params) != 1:
            raise MalformedFrame(f"CMD_ERROR with {len(params)} parameter bytes")
        return ErrorReport(params[0])
    if cmd in (Cmd.CMD_POS_REACHED, Cmd.CMD_MOVE_BLOCKED):
        if len(params) != 4:
            raise MalformedFrame(f"motion end 0x{cmd:02X} with {len(params)} parameter bytes")
        return MotionEnd(cmd == Cmd.CMD_MOVE_BLOCKED, _finite(struct.unpack("<f", params)[0]))
    if cmd == Cmd.GET_STATE:
        if len(params) != 14:
            raise MalformedFrame(f"GET_STATE reply with {len(params)} bytes, 14 expected")
        pos, speed, current, status, code = struct.unpack("<fffBB", params)
        return State(_finite(pos), _finite(speed), _finite(current), Status(status), code)
    if params == OK_BYTES:
        return Ok(cmd)
    raise MalformedFrame(f"unexpected reply 0x{cmd:02X} {params.hex()}")


def decode_request(msg: Message) -> tuple[int, float | None]:
    """(command, float parameter or None) of a master request (the emulator's side)."""
    if msg.cmd in (Cmd.MOVE_POS, Cmd.MOVE_GRIP, Cmd.MOVE_VEL):
        if len(msg.params) != 4:
            raise MalformedFrame(f"0x{msg.cmd:02X} with {len(msg.params)} parameter bytes, 4 expected")
        return msg.cmd, _finite(struct.unpack("<f", msg.params)[0])
    if msg.params:
        raise MalformedFrame(f"0x{msg.cmd:02X} takes no parameters, got {msg.params.hex()}")
    return msg.cmd, None


def _finite(value: float) -> float:
    if not math.isfinite(value):
        raise MalformedFrame(f"non-finite float {value}")
    return float(value)
