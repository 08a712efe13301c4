"""SMP codec: exact bytes both ways, fragmentation, and malformed frames refused."""

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.schunk_pg70 import protocol as p
from services.schunk_pg70.exceptions import MalformedFrame


def test_short_requests_are_single_frames_as_in_the_ipa320_driver():
    assert p.reference() == [bytes.fromhex("0192")]
    assert p.acknowledge() == [bytes.fromhex("018b")]
    assert p.stop() == [bytes.fromhex("0191")]
    assert p.get_state() == [bytes.fromhex("0195")]
    assert p.move_pos(34.0) == [bytes([5, 0xB0]) + struct.pack("<f", 34.0)]
    assert p.move_grip(2.0) == [bytes.fromhex("05b7") + struct.pack("<f", 2.0)]
    assert (p.command_id(12), p.reply_id(12), p.error_id(12)) == (0x50C, 0x70C, 0x30C)


def test_state_reply_is_three_fragments_laid_out_as_the_driver_reads_them():
    state = p.State(12.5, 80.0, 1.5, p.Status.REFERENCED | p.Status.MOVING, 0)
    frames = p.encode_state(state)
    body = struct.pack("<fffBB", 12.5, 80.0, 1.5, 0x03, 0)
    assert frames == [bytes([15, 0x84, 0x95]) + body[:5], bytes([9, 0x85]) + body[5:11], bytes([3, 0x86]) + body[11:]]
    d = p.Defragmenter()
    assert d.feed(frames[0]) is None and d.feed(frames[1]) is None
    assert p.decode_reply(d.feed(frames[2])) == state


def test_replies_decode():
    d = p.Defragmenter()
    assert p.decode_reply(d.feed(bytes.fromhex("03b04f4b"))) == p.Ok(0xB0)
    assert p.decode_reply(d.feed(bytes.fromhex("0288de"))) == p.ErrorReport(0xDE)
    assert p.decode_reply(d.feed(bytes([5, 0x93]) + struct.pack("<f", 30.0))) == p.MotionEnd(True, 30.0)
    assert p.decode_reply(d.feed(bytes([5, 0x94]) + struct.pack("<f", 68.0))) == p.MotionEnd(False, 68.0)


@pytest.mark.parametrize("frames", [
    [b"\x07\x95\x01"],  # D-Len says 7, 2 bytes follow
    [b"\x05\x85\x00\x00\x00\x00"],  # continuation without a start
    [b"\x01"],  # no command byte
    [bytes([15, 0x84, 0x95, 0, 0, 0, 0, 0]), b"\x01\x95"],  # a start cut short by a new message
    [bytes([15, 0x84, 0x95, 0, 0, 0, 0, 0]), bytes([8, 0x85, 0, 0, 0, 0, 0, 0])],  # wrong count to come
    [bytes([2, 0x94, 0])],  # motion end without its float
    [bytes([5, 0x94]) + struct.pack("<f", float("nan"))],
    [bytes.fromhex("03b04f4c")],  # not OK
])
def test_malformed_frames_raise(frames):
    d = p.Defragmenter()
    with pytest.raises(MalformedFrame):
        for f in frames:
            msg = d.feed(f)
            if msg is not None:
                p.decode_reply(msg)


@given(st.integers(0x80, 0xFF).filter(lambda c: c not in (0x84, 0x85, 0x86)), st.binary(max_size=40))
def test_any_message_round_trips_through_fragments(cmd, params):
    d = p.Defragmenter()
    frames = p.encode_message(cmd, params)
    assert all(2 <= len(f) <= 8 for f in frames)
    out = [d.feed(f) for f in frames]
    assert out[:-1] == [None] * (len(frames) - 1) and out[-1] == p.Message(cmd, params)
