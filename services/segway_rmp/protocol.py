"""Segway RMP200 CAN codec (docs/protocols.md, Segway RMP200 section). Pure: frames in, typed values out.

16-bit fields are big-endian slots ``s = d[2s] << 8 | d[2s+1]``; 32-bit values are
two slots, low word first: ``slot1 << 16 | slot0``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

from services.segway_rmp.exceptions import MalformedFrame
from shared import robot, slcan

CYCLE_FIRST = 0x400
CYCLE_LAST = 0x407
CYCLE_IDS = tuple(range(CYCLE_FIRST, CYCLE_LAST + 1))
COMMAND_ID = 0x413
SHUTDOWN_ID = 0x412
VELOCITY_LIMIT_COUNTS = 1176  # ≈ 3.54 m/s
TURN_LIMIT_COUNTS = 1024


class ConfigId(IntEnum):
    NONE = 0
    MAX_VELOCITY_SCALE = 10  # ×16, 0..16
    MAX_ACCELERATION_SCALE = 11  # ×16
    MAX_TURN_SCALE = 12  # ×16
    GAIN_SCHEDULE = 13
    CURRENT_LIMIT_SCALE = 14  # ×256
    BALANCE_LOCKOUT = 15
    OPERATIONAL_MODE = 16
    RESET_INTEGRATORS = 50


class OperationalMode(IntEnum):
    DISABLED = 0
    TRACTOR = 1
    BALANCE = 2
    POWER_DOWN = 3


@dataclass(frozen=True)
class RmpScaling:
    """Counts per unit of one RMP family."""

    per_mps: float = 332.0
    per_deg: float = 7.8  # pitch/roll (deg) and their rates, yaw rate (deg/s)
    per_m: float = 33215.0
    per_rev: float = 112644.0
    per_nm: float = 1094.0


RMP200 = RmpScaling()
RMP50_100 = RmpScaling(per_mps=401.0, per_m=40181.0, per_rev=117031.0, per_nm=1463.0)

# Turn-rate scale of 0x413 in counts per rad/s: sources disagree (docs/protocols.md).
TURN_SCALES = {
    "deg7.8": 7.8 * 180.0 / math.pi,  # deg/s × 7.8
    "rad1024pi": 1024.0 / math.pi,  # rad/s × 1024/π
}


def slot_u16(data: bytes, s: int) -> int:
    return (data[2 * s] << 8) | data[2 * s + 1]


def slot_i16(data: bytes, s: int) -> int:
    v = slot_u16(data, s)
    return v - 0x10000 if v & 0x8000 else v


def slots_i32(data: bytes, s: int) -> int:
    """Signed 32-bit value from slots s (low word) and s+1 (high word)."""
    v = (slot_u16(data, s + 1) << 16) | slot_u16(data, s)
    return v - (1 << 32) if v & 0x80000000 else v


def pack_slots(*values: int) -> bytes:
    """Four 16-bit slots, big-endian each (values taken modulo 2^16)."""
    return struct.pack(">4H", *(v & 0xFFFF for v in values))


def pack_i32_slots(a: int, b: int) -> bytes:
    """Two 32-bit values as four slots, low word first."""
    out = []
    for v in (a, b):
        v &= 0xFFFFFFFF
        out += [v & 0xFFFF, v >> 16]
    return pack_slots(*out)


@dataclass
class RmpCycle:
    """One 100 Hz burst, decoded. Units: m/s, m, rad, rad/s, N·m, V. ``missing``: ids of the cycle not seen."""

    pitch: float = 0.0
    pitch_rate: float = 0.0
    roll: float = 0.0
    roll_rate: float = 0.0
    v_left: float = 0.0
    v_right: float = 0.0
    yaw_rate: float = 0.0
    servo_frames: float = 0.0
    dist_left: float = 0.0
    dist_right: float = 0.0
    dist_fore_aft: float = 0.0
    yaw: float = 0.0
    torque_left: float = 0.0
    torque_right: float = 0.0
    operational_mode: int = 0
    gain_schedule: int = 0
    ui_battery: float = 0.0
    base_battery: float = 0.0
    cmd_velocity: float = 0.0
    cmd_turn_counts: int = 0
    seen: set[int] = field(default_factory=set)

    @property
    def missing(self) -> list[int]:
        return [i for i in CYCLE_IDS if i not in self.seen]


def decode_into(cycle: RmpCycle, arbitration_id: int, data: bytes, scaling: RmpScaling = RMP200) -> None:
    """Decode one status frame 0x400-0x407 into ``cycle``. Raises MalformedFrame."""
    if arbitration_id not in CYCLE_IDS:
        raise MalformedFrame(f"id 0x{arbitration_id:03x} is not an RMP status frame")
    if len(data) != 8:
        raise MalformedFrame(f"id 0x{arbitration_id:03x} with {len(data)} data bytes, expected 8")
    d = bytes(data)
    deg = math.radians(1.0) / scaling.per_deg
    i = arbitration_id
    if i == 0x401:
        cycle.pitch, cycle.pitch_rate = slot_i16(d, 0) * deg, slot_i16(d, 1) * deg
        cycle.roll, cycle.roll_rate = slot_i16(d, 2) * deg, slot_i16(d, 3) * deg
    elif i == 0x402:
        cycle.v_left, cycle.v_right = slot_i16(d, 0) / scaling.per_mps, slot_i16(d, 1) / scaling.per_mps
        cycle.yaw_rate = slot_i16(d, 2) * deg
        cycle.servo_frames = slot_u16(d, 3) * 0.01
    elif i == 0x403:
        cycle.dist_left, cycle.dist_right = slots_i32(d, 0) / scaling.per_m, slots_i32(d, 2) / scaling.per_m
    elif i == 0x404:
        cycle.dist_fore_aft = slots_i32(d, 0) / scaling.per_m
        cycle.yaw = slots_i32(d, 2) / scaling.per_rev * 2.0 * math.pi
    elif i == 0x405:
        cycle.torque_left, cycle.torque_right = slot_i16(d, 0) / scaling.per_nm, slot_i16(d, 1) / scaling.per_nm
    elif i == 0x406:
        cycle.operational_mode, cycle.gain_schedule = slot_u16(d, 0), slot_u16(d, 1)
        cycle.ui_battery = slot_u16(d, 2) * 0.0125 + 1.4
        cycle.base_battery = slot_u16(d, 3) / 4.0
    elif i == 0x407:
        cycle.cmd_velocity = slot_i16(d, 0) / scaling.per_mps
        cycle.cmd_turn_counts = slot_i16(d, 1)
    cycle.seen.add(i)


def odom_message(cycle: RmpCycle) -> dict:
    """``sensor/odom`` fields (docs/messages.md)."""
    return {
        "v_left": cycle.v_left, "v_right": cycle.v_right,
        "dist_left": cycle.dist_left, "dist_right": cycle.dist_right,
        "yaw_rate": cycle.yaw_rate, "pitch": cycle.pitch,
    }


class CycleResult(NamedTuple):
    """A finished burst (or None) and how many frames of the previous burst never came."""

    cycle: RmpCycle | None
    missing: int


class CycleAssembler:
    """Groups status frames into bursts: 0x400 opens one, 0x407 closes it.

    A burst closed by 0x407 is returned even with frames missing (their fields keep
    the last values); a burst cut short by the next 0x400 is counted as missing frames.
    """

    def __init__(self, scaling: RmpScaling = RMP200) -> None:
        self.scaling = scaling
        self._cycle: RmpCycle | None = None
        self._last = RmpCycle()

    def feed(self, arbitration_id: int, data: bytes) -> CycleResult:
        """Raises MalformedFrame (the frame is then ignored)."""
        if arbitration_id not in CYCLE_IDS:
            return CycleResult(None, 0)
        if len(data) != 8:
            raise MalformedFrame(f"id 0x{arbitration_id:03x} with {len(data)} data bytes, expected 8")
        missing = 0
        if arbitration_id == CYCLE_FIRST and self._cycle is not None:
            missing = len(self._cycle.missing)
            self._cycle = None
        if self._cycle is None:
            carry = {k: v for k, v in vars(self._last).items() if k != "seen"}
            self._cycle = RmpCycle(**carry)
        decode_into(self._cycle, arbitration_id, data, self.scaling)
        if arbitration_id == CYCLE_LAST:
            done, self._cycle = self._cycle, None
            self._last = done
            return CycleResult(done, missing + len(done.missing))
        return CycleResult(None, missing)


def wheels_to_body(u_left: float, u_right: float) -> tuple[float, float]:
    """Platform speed (m/s) and yaw rate (rad/s) from wheel speeds in rev/s. Eq. 9-12:

    v = π d_wheel (u_l + u_r) / 2,  ω = π d_wheel (u_r − u_l) / d_wheelbase.
    """
    v = math.pi * robot.WHEEL_DIAMETER * (u_left + u_right) / 2.0
    w = math.pi * robot.WHEEL_DIAMETER * (u_right - u_left) / robot.WHEELBASE
    return v, w


class CommandCounts(NamedTuple):
    velocity: int
    turn: int
    clipped: bool


def command_counts(velocity: float, yaw_rate: float, turn_scale: str = "deg7.8", scaling: RmpScaling = RMP200) -> CommandCounts:
    """0x413 counts for a speed (m/s) and yaw rate (rad/s), clipped to the RMP's limits."""
    if not (math.isfinite(velocity) and math.isfinite(yaw_rate)):
        return CommandCounts(0, 0, True)
    v = int(round(velocity * scaling.per_mps))
    t = int(round(yaw_rate * TURN_SCALES[turn_scale]))
    vc = max(-VELOCITY_LIMIT_COUNTS, min(VELOCITY_LIMIT_COUNTS, v))
    tc = max(-TURN_LIMIT_COUNTS, min(TURN_LIMIT_COUNTS, t))
    return CommandCounts(vc, tc, vc != v or tc != t)


def encode_command(velocity_counts: int, turn_counts: int, config_id: int = ConfigId.NONE, config_param: int = 0) -> bytes:
    """Data of a 0x413 frame: velocity, turn, configuration id, its parameter (big-endian slots)."""
    if abs(velocity_counts) > VELOCITY_LIMIT_COUNTS or abs(turn_counts) > TURN_LIMIT_COUNTS:
        raise MalformedFrame(f"command {velocity_counts}/{turn_counts} counts beyond the RMP limits")
    return pack_slots(velocity_counts, turn_counts, int(config_id), config_param)


class DecodedCommand(NamedTuple):
    velocity_counts: int
    turn_counts: int
    config_id: int
    config_param: int


def decode_command(data: bytes) -> DecodedCommand:
    if len(data) != 8:
        raise MalformedFrame(f"0x413 with {len(data)} data bytes, expected 8")
    return DecodedCommand(slot_i16(data, 0), slot_i16(data, 1), slot_u16(data, 2), slot_u16(data, 3))


# --- slcan (Lawicel ASCII): the adapter's serial protocol, in shared/slcan.py -----------------


def slcan_frame(arbitration_id: int, data: bytes) -> bytes:
    """``t<id:3 hex><dlc><data hex>\\r`` for a standard 11-bit frame. Raises MalformedFrame."""
    try:
        return slcan.slcan_frame(arbitration_id, data)
    except slcan.MalformedSlcanLine as exc:
        raise MalformedFrame(str(exc)) from exc


def parse_slcan_frame(line: bytes) -> tuple[int, bytes]:
    """Parse one ``t...`` line (without its \\r). Raises MalformedFrame."""
    try:
        return slcan.parse_slcan_frame(line)
    except slcan.MalformedSlcanLine as exc:
        raise MalformedFrame(str(exc)) from exc
