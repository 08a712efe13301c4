"""LMS2xx telegram codec: exact bytes against the check values of docs/protocols.md, resynchronisation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from services.sick_lms import protocol as p
from services.sick_lms.exceptions import CrcMismatch, MalformedTelegram


@pytest.mark.parametrize(
    "frame, crc",
    [
        (bytes([0x02, 0x00, 0x0A, 0x00, 0x20, 0x00]) + b"SICK_LMS", "bec5"),
        (bytes.fromhex("020002002024"), "3408"),
        (bytes.fromhex("020002002025"), "3508"),
        (bytes.fromhex("020002003001"), "3118"),
    ],
)
def test_crc_check_values(frame, crc):
    assert p.crc16(frame).to_bytes(2, "little").hex() == crc


def test_requests_are_exact_bytes():
    assert p.request_installation_mode() == bytes.fromhex("02000a002000") + b"SICK_LMS" + bytes.fromhex("bec5")
    assert p.request_continuous_mode() == bytes.fromhex("0200020020243408")
    assert p.request_on_request_mode() == bytes.fromhex("0200020020253508")
    assert p.request_scan() == bytes.fromhex("0200020030013118")


def test_request_fields():
    baud = p.request_baud(500000)
    assert baud[:6] == bytes.fromhex("020002002048")
    variant = p.request_variant(180, 0.5)
    assert variant[:9] == bytes.fromhex("020005003bb4003200")  # 180 = 0x00b4, 50 = 0x0032, little-endian
    with pytest.raises(MalformedTelegram):
        p.request_variant(180, 0.25)
    with pytest.raises(MalformedTelegram):
        p.request_baud(115200)


def test_reply_round_trip_and_crc_error():
    frame = p.build_reply(p.CMD_MODE, b"\x00", status=0x10)
    assert frame[:7] == bytes.fromhex("028003" "00a0" "0010")
    tg = p.parse_telegram(frame)
    assert (tg.is_reply, tg.code, tg.data, tg.status) == (True, 0xA0, b"\x00", 0x10)
    bad = frame[:-2] + bytes([frame[-2] ^ 1, frame[-1]])
    with pytest.raises(CrcMismatch):
        p.parse_telegram(bad)
    with pytest.raises(MalformedTelegram):
        p.parse_telegram(frame[:-1])


def test_stream_resynchronises_after_garbage_fake_stx_and_bad_crc():
    good = p.build_reply(p.CMD_STATUS, b"hello")
    corrupted = good[:-2] + b"\x00\x00"
    fake_stx = bytes([p.STX, 0x80, 0x05, 0x00, 0x42])  # claims 5 bytes that never come as a telegram
    stream = p.TelegramStream(expect_address=p.REPLY_ADDRESS_FLAG)
    wire = b"\x55\xaa\x01" + fake_stx + corrupted + bytes([p.ACK]) + good + bytes([p.NAK])
    events = [stream.feed(bytes([b])) for b in wire]  # byte by byte, the worst case
    telegrams = [t for e in events for t in e.telegrams]
    assert [t.data for t in telegrams] == [b"hello"]
    assert sum(e.crc_errors for e in events) >= 1
    assert sum(e.acks for e in events) == 1 and sum(e.naks for e in events) == 1
    assert sum(e.garbage_bytes for e in events) >= 3
    assert stream.pending == 0


@settings(max_examples=60, deadline=None)
@given(garbage=st.binary(max_size=60), payload=st.binary(max_size=40))
def test_stream_finds_telegram_after_any_garbage_without_stx(garbage, payload):
    garbage = bytes(b for b in garbage if b not in (p.STX, p.ACK, p.NAK))
    frame = p.build_reply(p.CMD_STATUS, payload)
    ev = p.TelegramStream().feed(garbage + frame)
    assert [t.data for t in ev.telegrams] == [payload]
    assert ev.garbage_bytes == len(garbage)


def test_scan_encode_decode():
    counts = np.arange(181, dtype=np.uint16) * 3
    flags = np.zeros(181, dtype=np.uint16)
    flags[10] = 0b101
    data = p.encode_scan_data(counts, unit=p.UNIT_CM, flags=flags, telegram_index=7)
    assert data[:2] == bytes([181, 0x00])  # info: 181 values, unit cm
    assert data[2 + 2 * 10 : 4 + 2 * 10] == (30 | (0b101 << 13)).to_bytes(2, "little")
    scan = p.decode_scan(data)
    np.testing.assert_allclose(scan.ranges, counts * 0.01)
    assert scan.flags[10] == 0b101 and scan.telegram_index == 7 and scan.unit_m == 0.01
    mm = p.decode_scan(p.encode_scan_data(counts, unit=p.UNIT_MM))
    np.testing.assert_allclose(mm.ranges, counts * 0.001)
    with pytest.raises(MalformedTelegram):
        p.decode_scan(data[:-5])


def test_scan_geometry():
    amin, inc = p.scan_geometry(181)
    assert amin == pytest.approx(-math.pi / 2) and inc == pytest.approx(math.radians(1.0))
    amin, inc = p.scan_geometry(361)
    assert amin + 360 * inc == pytest.approx(math.pi / 2)
    with pytest.raises(MalformedTelegram):
        p.scan_geometry(180)


def test_config_unit_byte():
    cfg = bytes(32)
    assert p.config_with_unit(cfg, p.UNIT_MM)[7] == 1
    assert p.request_write_config(p.config_with_unit(cfg, p.UNIT_MM))[4] == p.CMD_WRITE_CONFIG


def test_scan_message_caps_ranges_at_the_robot_range_max():
    from services.sick_lms.bridge import scan_message

    counts = np.full(181, 1200, dtype=np.uint16)  # 12 m in cm
    counts[0] = 250
    msg = scan_message(p.decode_scan(p.encode_scan_data(counts)))
    assert msg["range_max"] == 8.0 and msg["ranges"][0] == pytest.approx(2.5) and msg["ranges"][1] == 8.0


def test_status_byte():
    assert p.decode_status(0x00) == (0, False, False)
    assert p.decode_status(0xC4) == (4, True, True)
