"""RMP200 CAN codec: exact bytes of 0x413 and of status frames, slots, cycles, slcan lines."""

import math

import pytest

from services.segway_rmp import protocol as p
from services.segway_rmp.exceptions import MalformedFrame
from shared import robot


def test_command_bytes_are_big_endian_slots():
    # 0.5 m/s -> 166 counts = 0x00a6; turn -100 counts = 0xff9c; config 16 (mode) = tractor 1
    assert p.encode_command(166, -100, p.ConfigId.OPERATIONAL_MODE, 1) == bytes.fromhex("00a6ff9c00100001")
    assert p.encode_command(0, 0) == bytes(8)
    assert p.decode_command(bytes.fromhex("00a6ff9c00100001")) == (166, -100, 16, 1)
    with pytest.raises(MalformedFrame):
        p.encode_command(1177, 0)
    with pytest.raises(MalformedFrame):
        p.decode_command(b"\x00" * 7)


def test_command_counts_and_limits():
    assert p.command_counts(0.5, 0.0).velocity == 166
    assert p.command_counts(10.0, 0.0) == (1176, 0, True)
    # 1 rad/s: deg/s x 7.8 -> 446.9 counts; rad/s x 1024/pi -> 325.9 counts
    assert p.command_counts(0.0, 1.0, "deg7.8").turn == 447
    assert p.command_counts(0.0, 1.0, "rad1024pi").turn == 326
    assert p.command_counts(0.0, -5.0, "deg7.8") == (0, -1024, True)
    assert p.command_counts(float("nan"), 0.0) == (0, 0, True)


def test_wheels_to_body_eq_9_to_12():
    v, w = p.wheels_to_body(1.0, 1.0)
    assert v == pytest.approx(math.pi * robot.WHEEL_DIAMETER) and w == 0.0
    v, w = p.wheels_to_body(-0.5, 0.5)
    assert v == 0.0 and w == pytest.approx(math.pi * robot.WHEEL_DIAMETER / robot.WHEELBASE)


def test_status_frames_decode_exact_bytes():
    cycle = p.RmpCycle()
    # 0x402: left 1.0 m/s = 332 = 0x014c, right -0.5 m/s = -166 = 0xff5a, yaw 10 deg/s = 78 = 0x004e
    p.decode_into(cycle, 0x402, bytes.fromhex("014cff5a004e0064"))
    assert cycle.v_left == pytest.approx(1.0) and cycle.v_right == pytest.approx(-0.5)
    assert cycle.yaw_rate == pytest.approx(math.radians(10.0))
    assert cycle.servo_frames == pytest.approx(1.0)
    # 0x403: left 2 m = 66430 = 0x0001_037e (low word first), right -1 m = -33215 = 0xffff_7e41
    p.decode_into(cycle, 0x403, bytes.fromhex("037e0001" "7e41ffff"))
    assert cycle.dist_left == pytest.approx(2.0) and cycle.dist_right == pytest.approx(-1.0)
    # 0x401: pitch -2 deg = -15.6 -> -16 counts = 0xfff0
    p.decode_into(cycle, 0x401, bytes.fromhex("fff0000000000000"))
    assert cycle.pitch == pytest.approx(math.radians(-16 / 7.8))
    # 0x404: yaw a quarter revolution = 28161 counts
    p.decode_into(cycle, 0x404, p.pack_i32_slots(0, 28161))
    assert cycle.yaw == pytest.approx(math.pi / 2, abs=1e-4)
    p.decode_into(cycle, 0x406, bytes.fromhex("0001000203480120"))
    assert (cycle.operational_mode, cycle.gain_schedule) == (1, 2)
    assert cycle.ui_battery == pytest.approx(0x0348 * 0.0125 + 1.4) and cycle.base_battery == pytest.approx(0x120 / 4)
    with pytest.raises(MalformedFrame):
        p.decode_into(cycle, 0x402, b"\x01\x02")
    with pytest.raises(MalformedFrame):
        p.decode_into(cycle, 0x413, bytes(8))


def test_pack_i32_slots_round_trip():
    data = p.pack_i32_slots(-123456, 7654321)
    assert p.slots_i32(data, 0) == -123456 and p.slots_i32(data, 2) == 7654321


def burst(v_left_counts=0):
    frames = [(i, bytes(8)) for i in p.CYCLE_IDS]
    frames[2] = (0x402, p.pack_slots(v_left_counts, 0, 0, 0))
    return frames


def test_assembler_emits_on_0x407_and_counts_missing_frames():
    asm = p.CycleAssembler()
    results = [asm.feed(i, d) for i, d in burst(332)]
    assert results[-1].cycle is not None and results[-1].cycle.v_left == pytest.approx(1.0)
    assert sum(r.missing for r in results) == 0
    # second burst without 0x403: emitted, one frame missing, old fields carried over
    results = [asm.feed(i, d) for i, d in burst(166) if i != 0x403]
    assert results[-1].cycle.v_left == pytest.approx(0.5) and results[-1].missing == 1
    # a burst cut short by the next 0x400 (0x407 lost): its 7 seen frames counted as 1 missing
    for i, d in burst()[:-1]:
        asm.feed(i, d)
    assert asm.feed(0x400, bytes(8)).missing == 1
    with pytest.raises(MalformedFrame):
        asm.feed(0x402, b"\x00")
    assert p.odom_message(results[-1].cycle).keys() == {"v_left", "v_right", "dist_left", "dist_right", "yaw_rate", "pitch"}


def test_slcan_lines():
    assert p.slcan_frame(0x413, bytes.fromhex("00a6ff9c00100001")) == b"t413800A6FF9C00100001\r"
    assert p.parse_slcan_frame(b"t4023AABBCC") == (0x402, bytes.fromhex("aabbcc"))
    for bad in (b"t40Z8000000000000000", b"t4028AABB", b"x", "tä".encode()):
        with pytest.raises(MalformedFrame):
            p.parse_slcan_frame(bad)


from hypothesis import given, settings, strategies as st  # noqa: E402

from services.segway_rmp.bridge import wheel_command_to_counts  # noqa: E402

i16 = st.integers(-0x8000, 0x7FFF)
i32 = st.integers(-(1 << 31), (1 << 31) - 1)


@settings(deadline=None)
@given(a=i16, b=i16, c=i16, d=i16)
def test_i16_slots_round_trip(a, b, c, d):
    data = p.pack_slots(a, b, c, d)
    assert [p.slot_i16(data, s) for s in range(4)] == [a, b, c, d]
    assert p.parse_slcan_frame(p.slcan_frame(0x402, data)[:-1]) == (0x402, data)


@settings(deadline=None)
@given(a=i32, b=i32)
def test_i32_slots_round_trip(a, b):
    data = p.pack_i32_slots(a, b)
    assert (p.slots_i32(data, 0), p.slots_i32(data, 2)) == (a, b)


@settings(deadline=None)
@given(u_left=st.floats(-5, 5), u_right=st.floats(-5, 5), scale=st.sampled_from(sorted(p.TURN_SCALES)))
def test_any_wheel_command_encodes_within_the_limits(u_left, u_right, scale):
    c = wheel_command_to_counts(u_left, u_right, scale)
    data = p.encode_command(c.velocity, c.turn)  # raises if beyond the RMP's limits
    assert abs(p.decode_command(data).velocity_counts) <= round(robot.V_MAX * 332)
