"""The LMS bridge's device loop against the emulator on a real pty: handshake, streaming, every fault."""

import threading
import time

import numpy as np
import pytest

from services.sick_lms import protocol as p
from services.sick_lms.bridge import LmsBridge, LmsSettings
from services.sick_lms.emulator import LmsDevice, LmsEmulator
from tests.conftest import wait_until


def test_device_answers_handshake_requests_with_exact_bytes():
    dev = LmsDevice()
    tg = p.parse_telegram(p.request_baud(500000))
    reply = dev.handle(tg)
    assert reply == p.build_reply(0x20, b"\x00")
    assert reply[:7] == bytes.fromhex("02800300a00000")
    assert dev.pending_baud == 500000
    assert dev.handle(p.parse_telegram(p.request_variant(180, 0.5)))[5] == 0x01
    assert dev.handle(p.parse_telegram(p.request_write_config(bytes(32))))[5] == 0x00  # not in installation mode
    dev.handle(p.parse_telegram(p.request_installation_mode()))
    assert dev.handle(p.parse_telegram(p.request_write_config(p.config_with_unit(bytes(32), p.UNIT_MM))))[5] == 0x01
    unknown = p.parse_telegram(dev.handle(p.Telegram(0, 0x55, b"")))
    assert unknown.code == p.UNKNOWN_COMMAND_REPLY
    scan = p.parse_telegram(dev.scan_telegram(0.0))
    assert scan.code == p.REPLY_SCAN and p.decode_scan(scan.data).ranges.size == 361


class Running:
    """A bridge device loop in a thread against an in-process emulator."""

    def __init__(self, emu: LmsEmulator, **kw):
        self.scans: list[dict] = []
        kw.setdefault("baud_switch_wait", 0.02)
        kw.setdefault("reconnect_wait", 0.05)
        self.bridge = LmsBridge(LmsSettings(port=emu.path, **kw), self.scans.append)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.run, args=(self.stop,), daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)

    def wait_scans(self, n: int, timeout: float = 10.0) -> None:
        start = len(self.scans)
        wait_until(lambda: len(self.scans) >= start + n, timeout, what=f"{n} more scans")

    @property
    def c(self):
        return self.bridge.counters


@pytest.mark.parametrize("baud, resolution, beams", [(500000, 1.0, 181), (38400, 0.5, 361)])
def test_handshake_then_streaming(baud, resolution, beams):
    with LmsEmulator() as emu, Running(emu, baud=baud, resolution=resolution) as run:
        run.wait_scans(3)
        st = emu.device.state
        assert (st.baud, st.resolution_deg, st.unit, st.streaming) == (baud, resolution, p.UNIT_CM, True)
        msg = run.scans[-1]
        assert msg["ranges"].shape == (beams,)
        assert msg["angle_min"] == pytest.approx(-np.pi / 2)
        assert msg["angle_increment"] * (beams - 1) == pytest.approx(np.pi)
        assert msg["range_max"] == 8.0
        assert msg["ranges"][beams // 2] == pytest.approx(3.0, abs=0.35)  # the emulator's wall ahead
        assert run.bridge.health()["device_lost"] == 0


def test_garbage_and_bad_crc_are_counted_and_streaming_goes_on():
    with LmsEmulator() as emu, Running(emu) as run:
        run.wait_scans(2)
        emu.inject("garbage 40")
        emu.inject("bad_crc 3")
        wait_until(lambda: run.c["crc_errors"] >= 3 and run.c["garbage_bytes"] >= 40, what="faults counted")
        run.wait_scans(5)
        assert run.c["handshakes"] == 1  # no reconnection was needed


def test_telegram_broken_off_mid_way_is_dropped_after_35_ms_of_silence():
    # 0.2 s of silence follows each broken telegram; the gap rule, not a later CRC failure, must catch it
    with LmsEmulator() as emu, Running(emu) as run:
        run.wait_scans(2)
        emu.inject("truncate 2")
        wait_until(lambda: run.c["broken_telegrams"] >= 2, what="broken telegrams counted")
        run.wait_scans(5)
        assert run.c["handshakes"] == 1


def test_scanner_status_pollution_and_errors():
    with LmsEmulator() as emu, Running(emu) as run:
        run.wait_scans(2)
        emu.inject("status 0x80")  # pollution: scans still good, flag raised
        wait_until(lambda: run.bridge.health()["pollution"] == 1, what="pollution flag")
        run.wait_scans(2)
        emu.inject("status 0x43")  # error + implausible: scans withheld
        wait_until(lambda: run.c["status_errors"] >= 3 and run.c["implausible_scans"] >= 3, what="status errors")
        n = len(run.scans)
        time.sleep(0.1)
        assert len(run.scans) == n
        emu.inject("status 0x00")
        run.wait_scans(2)
        assert run.bridge.health()["status_level"] == 0


def test_nak_and_silence_during_handshake_are_retried():
    with LmsEmulator() as emu:
        emu.inject("nak 2")
        emu.inject("drop 1")  # one reply lost: the bridge times out and retries
        with Running(emu) as run:
            run.wait_scans(2)
            assert run.c["naks"] >= 2
            assert run.c["retries"] >= 2
            assert run.c["timeouts"] >= 1


def test_device_lost_then_back():
    with LmsEmulator() as emu, Running(emu, scan_timeout=0.3) as run:
        run.wait_scans(2)
        emu.inject("stop")
        wait_until(lambda: run.bridge.device_lost, what="device lost")
        assert run.c["device_lost_events"] == 1 and run.c["timeouts"] >= 1
        n = len(run.scans)
        time.sleep(0.3)
        assert len(run.scans) == n  # nothing stale is republished while the scanner is silent
        emu.inject("resume")
        run.wait_scans(3)
        assert not run.bridge.device_lost and run.c["handshakes"] >= 2


def test_power_cycle_back_to_9600_is_recovered():
    with LmsEmulator() as emu, Running(emu, scan_timeout=0.3) as run:
        run.wait_scans(2)
        emu.inject("reset")  # power-on state: 9600 baud, not streaming
        wait_until(lambda: run.c["device_lost_events"] >= 1, what="silence noticed")
        run.wait_scans(3)
        assert emu.device.state.baud == 500000 and emu.device.state.streaming


def test_bridge_restart_finds_a_scanner_already_at_the_target_rate():
    with LmsEmulator() as emu:
        with Running(emu) as run:
            run.wait_scans(2)
        assert emu.device.state.baud == 500000 and emu.device.state.streaming
        with Running(emu) as run:  # a new bridge starts at 9600: garbage, no ACK, then the target rate
            run.wait_scans(3)
            assert run.c["timeouts"] + run.c["naks"] >= 3  # noise may hold a NAK byte
            assert run.bridge.health()["baud"] == 500000
        assert emu.garbled_rx > 0


def test_a_bridge_that_forgets_to_switch_gets_only_noise():
    with LmsEmulator() as emu:
        emu.device.state.baud = 500000  # as if switched, but the host stays at 9600
        emu.device.state.streaming = True
        import serial

        with serial.Serial(emu.path, 9600, timeout=0.3) as ser:
            data = ser.read(2000)
        events = p.TelegramStream().feed(data)
        assert len(data) > 0 and not any(t.code == p.REPLY_SCAN for t in events.telegrams)
