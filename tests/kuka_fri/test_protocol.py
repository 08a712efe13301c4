"""FRI 1.x codec and joint commanding: sizes, byte offsets, sequence counters, mirroring, limits."""

import struct

import numpy as np
import pytest

from services.kuka_fri import protocol as p
from services.kuka_fri.commander import JointVelocityEstimator, decide_command, integrate_joint_command, LIMIT_MARGIN
from services.kuka_fri.exceptions import BadDatagram
from shared.kinematics import JOINT_LIMITS, VELOCITY_LIMITS


def measurement(state=p.FriState.CMD, quality=p.FriQuality.PERFECT, power=0x7F, seq=5):
    m = p.new_measurement()
    m["head"]["sendSeqCount"] = seq
    m["intf"]["state"], m["intf"]["quality"] = state, quality
    m["intf"]["desiredCmdSampleTime"] = m["intf"]["desiredMsrSampleTime"] = 0.002
    m["robot"]["power"] = power
    m["data"]["cmdJntPos"] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]
    m["data"]["cmdJntPosFriOffset"] = 0.01
    m["krl"]["realData"][3] = 42.0
    return m


def test_sizes_and_headers_are_exact_bytes():
    assert p.MEASUREMENT_SIZE == 916 and p.COMMAND_SIZE == 376
    raw = p.encode(measurement(seq=0x1234))
    assert raw[:8] == bytes.fromhex("3412" "0000" "9403" "0620")  # seq, refl, 916, 0x2006 little-endian
    c = p.build_answer(p.decode_measurement(raw), send_seq=0xABCD, joint_positions=np.zeros(7))
    out = p.encode(c)
    assert len(out) == 376 and out[:8] == bytes.fromhex("cdab" "3412" "7801" "0510")


def test_field_offsets():
    raw = p.encode(measurement())
    assert struct.unpack_from("<f", raw, 8 + 4 * 3)[0] == 42.0  # KRL realData[3]
    state, quality = struct.unpack_from("<HH", raw, 140 + 4)  # after the 132-byte KRL block and the timestamp
    assert (state, quality) == (p.FriState.CMD, p.FriQuality.PERFECT)
    assert struct.unpack_from("<H", raw, 180)[0] == 0x7F  # robot power after the 40-byte interface block
    assert struct.unpack_from("<7f", raw, 216 + 4 * 19) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])  # cmdJntPos after msrJntPos[7], msrCartPos[12]
    cmd = p.encode(p.build_answer(measurement(), 1, np.arange(7) * 0.5))
    assert struct.unpack_from("<I", cmd, 140)[0] == p.CommandFlags.JOINT_POSITION
    assert struct.unpack_from("<7f", cmd, 144) == pytest.approx(np.arange(7) * 0.5)
    assert struct.unpack_from("<f", cmd, 8 + 12)[0] == 42.0  # KRL block echoed


def test_bad_datagrams_are_named():
    raw = bytearray(p.encode(measurement()))
    with pytest.raises(BadDatagram):
        p.decode_measurement(bytes(raw[:-4]))
    wrong_id = bytearray(raw)
    wrong_id[6:8] = (0x1005).to_bytes(2, "little")
    with pytest.raises(BadDatagram):
        p.decode_measurement(bytes(wrong_id))
    wrong_size = bytearray(raw)
    wrong_size[4:6] = (900).to_bytes(2, "little")
    with pytest.raises(BadDatagram):
        p.decode_measurement(bytes(wrong_size))
    with pytest.raises(BadDatagram):
        p.decode_command(bytes(raw[:376]))


def test_monitor_mode_and_power_off_mirror():
    for m in (measurement(state=p.FriState.MON), measurement(power=0)):
        d = decide_command(m, np.zeros(7), np.ones(7))
        assert d.mode == "mirror"
        np.testing.assert_allclose(d.joint_positions, np.arange(1, 8) * 0.1 + 0.01, atol=1e-6)


def test_hold_when_stale_or_quality_low():
    q_last = np.full(7, 0.3)
    d = decide_command(measurement(), q_last, None)
    assert d.mode == "hold" and d.reason == "cmd/arm stale"
    np.testing.assert_array_equal(d.joint_positions, q_last)
    d = decide_command(measurement(quality=p.FriQuality.BAD), q_last, np.ones(7))
    assert d.mode == "hold" and d.reason == "quality below OK"
    d = decide_command(measurement(), None, None)  # first cycle in CMD, nothing sent yet: the mirrored position
    np.testing.assert_allclose(d.joint_positions, np.arange(1, 8) * 0.1 + 0.01, atol=1e-6)
    d = decide_command(measurement(), q_last, np.array([np.nan] * 7))
    assert d.mode == "hold"


def test_move_integrates_over_the_command_sample_time():
    d = decide_command(measurement(quality=p.FriQuality.OK), np.zeros(7), np.full(7, 0.5))
    assert d.mode == "move"
    np.testing.assert_allclose(d.joint_positions, np.full(7, 0.5 * 0.002))


def test_velocity_and_position_limits():
    q = integrate_joint_command(np.zeros(7), np.full(7, 100.0), 0.01)
    np.testing.assert_allclose(q, VELOCITY_LIMITS * 0.01)
    q = integrate_joint_command(JOINT_LIMITS - 0.001, np.full(7, 1.0), 0.01)
    np.testing.assert_allclose(q, JOINT_LIMITS - LIMIT_MARGIN)


def test_velocity_estimator():
    est = JointVelocityEstimator(smoothing=1.0)
    est.update(np.zeros(7), 0.001)
    np.testing.assert_allclose(est.update(np.full(7, 0.002), 0.002), np.full(7, 1.0))


from hypothesis import given, settings, strategies as st  # noqa: E402

joint = st.floats(-3.0, 3.0, width=32)


@settings(deadline=None)
@given(q=st.lists(joint, min_size=7, max_size=7), seq=st.integers(0, 0xFFFF))
def test_measurement_and_answer_round_trip(q, seq):
    m = measurement(seq=seq)
    m["data"]["msrJntPos"] = q
    back = p.decode_measurement(p.encode(m))
    np.testing.assert_array_equal(back["data"]["msrJntPos"], np.asarray(q, dtype=np.float32))
    answer = p.decode_command(p.encode(p.build_answer(back, (seq + 1) & 0xFFFF, q)))
    assert int(answer["head"]["reflSeqCount"]) == seq
    np.testing.assert_array_equal(answer["cmd"]["jntPos"], np.asarray(q, dtype=np.float32))


@settings(deadline=None)
@given(q=st.lists(st.floats(-4.0, 4.0), min_size=7, max_size=7), qd=st.lists(st.floats(-1e3, 1e3), min_size=7, max_size=7))
def test_integration_never_leaves_the_limits(q, qd):
    out = integrate_joint_command(np.clip(q, -JOINT_LIMITS, JOINT_LIMITS), qd, 0.001)
    assert np.all(np.abs(out) <= JOINT_LIMITS - LIMIT_MARGIN + 1e-12)
