"""LMS291 device side of the bridge: handshake, streaming, faults. Zenoh-free, runs in one thread.

``LmsBridge.run(stop_event)`` loops: connect (handshake) -> stream scans -> on
silence, count a time-out and mark the device lost -> connect again. Every decoded
scan goes to ``on_scan(message_dict)``; counters live in ``self.counters``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial

from services.sick_lms import protocol as p
from services.sick_lms.exceptions import (
    DeviceTimeout,
    HandshakeFailed,
    LmsError,
    MalformedTelegram,
    Nak,
)
from shared import robot


@dataclass(frozen=True)
class LmsSettings:
    """Device settings. ``baud``: 38400 or 500000; ``resolution``: 1.0 or 0.5 deg (180 deg variant)."""

    port: str
    baud: int = 500000
    resolution: float = 1.0
    unit: int = p.UNIT_CM  # cm: the 8 m mode of shared/robot.py
    ack_timeout: float = 0.06  # s, drivers wait 60 ms for ACK/NAK
    retries: int = 3
    reply_timeout: float = 1.0  # s, docs/protocols.md
    mode_timeout: float = 3.0  # s, a mode change can take up to 3 s
    baud_switch_wait: float = 0.3  # s, 250-500 ms after a baud change
    scan_timeout: float = 0.5  # s of silence in streaming mode before the device counts as lost
    reconnect_wait: float = 0.5  # s between handshake attempts

    def __post_init__(self) -> None:
        if self.baud not in (9600, 19200, 38400, 500000):
            raise ValueError(f"baud {self.baud} not one of 9600, 19200, 38400, 500000")
        if self.resolution not in (1.0, 0.5):
            raise ValueError(f"resolution {self.resolution} deg: the 180 deg variant has 1.0 or 0.5")


log = logging.getLogger("mobman.sick_lms")

COUNTER_NAMES = (
    "scans", "crc_errors", "garbage_bytes", "naks", "timeouts", "retries",
    "malformed", "handshakes", "device_lost_events", "callback_errors", "broken_telegrams",
    "status_errors", "implausible_scans",
)


def scan_message(scan: p.Scan) -> dict:
    """``sensor/scan`` fields (docs/messages.md) from a decoded scan.

    ``range_max`` is ``robot.LASER_RANGE_MAX`` (8 m), as in the simulator; farther
    readings (and the mm mode's error codes near 8.19 m) are reported as range_max,
    which downstream treats as "no return".
    """
    angle_min, inc = p.scan_geometry(scan.ranges.size)
    return {
        "ranges": np.minimum(scan.ranges, robot.LASER_RANGE_MAX),
        "angle_min": angle_min,
        "angle_increment": inc,
        "range_max": robot.LASER_RANGE_MAX,
    }


class LmsBridge:
    def __init__(self, settings: LmsSettings, on_scan: Callable[[dict], None]) -> None:
        self.settings = settings
        self.on_scan = on_scan
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self.device_lost = True
        self.streaming = False
        self._ser: serial.Serial | None = None
        self._stream = p.TelegramStream(expect_address=p.REPLY_ADDRESS_FLAG)
        self._last_scan = 0.0
        self._last_byte = 0.0
        self.status = p.decode_status(0)

    # --- health ---
    def health(self) -> dict:
        return {**self.counters, "device_lost": int(self.device_lost), "streaming": int(self.streaming),
                "baud": self._ser.baudrate if self._ser else 0,
                "status_level": self.status.level, "pollution": int(self.status.pollution)}

    # --- serial line ---
    def _open(self) -> None:
        if self._ser is None:
            self._ser = serial.Serial(self.settings.port, 9600, timeout=0.01)
        self._ser.baudrate = 9600

    def close(self) -> None:
        if self._ser is not None:
            self._ser.close()
            self._ser = None

    def _read_events(self, timeout: float) -> p.StreamEvents:
        assert self._ser is not None
        self._ser.timeout = timeout
        chunk = self._ser.read(max(1, self._ser.in_waiting))
        now = time.monotonic()
        if chunk:
            self._last_byte = now
        elif self._stream.pending and now - self._last_byte > p.INTER_BYTE_TIMEOUT:
            # Judged only on an empty read: after our own thread was delayed, the read returns data instead.
            self.counters["broken_telegrams"] += 1
            self.counters["garbage_bytes"] += self._stream.discard_pending()
        ev = self._stream.feed(chunk)
        self.counters["crc_errors"] += ev.crc_errors
        self.counters["garbage_bytes"] += ev.garbage_bytes
        return ev

    def transact(self, request: bytes, timeout: float | None = None) -> p.Telegram:
        """Send ``request``; wait for ACK (retrying on NAK or silence) then for its reply telegram.

        Raises:
            Nak: every attempt was refused.
            DeviceTimeout: no ACK or no reply within the time-outs, after every retry.
        """
        assert self._ser is not None
        want = p.reply_code(request[4])
        timeout = self.settings.reply_timeout if timeout is None else timeout
        last: LmsError = DeviceTimeout("no attempt")
        for attempt in range(self.settings.retries):
            if attempt:
                self.counters["retries"] += 1
            self._ser.reset_input_buffer()
            self._stream.reset()
            self._ser.write(request)
            try:
                return self._await_reply(want, timeout)
            except Nak as exc:
                self.counters["naks"] += 1
                last = exc
            except DeviceTimeout as exc:
                self.counters["timeouts"] += 1
                last = exc
        raise last

    def _await_reply(self, want: int, timeout: float) -> p.Telegram:
        acked = False
        t0 = time.monotonic()
        while True:
            elapsed = time.monotonic() - t0
            limit = timeout if acked else self.settings.ack_timeout
            if elapsed > limit:
                raise DeviceTimeout(f"{'reply' if acked else 'ACK'} to 0x{(want - 0x80) & 0xFF:02x} not in {limit:.3f} s")
            ev = self._read_events(0.005)
            if ev.naks and not acked:
                raise Nak(f"NAK to 0x{(want - 0x80) & 0xFF:02x}")
            acked = acked or ev.acks > 0 or bool(ev.telegrams)
            for tg in ev.telegrams:
                if tg.code == want:
                    return tg
                if tg.code == p.UNKNOWN_COMMAND_REPLY:
                    raise MalformedTelegram(f"scanner does not know command 0x{(want - 0x80) & 0xFF:02x}")

    # --- start-up ---
    def handshake(self) -> None:
        """Baud switch, variant, unit, continuous mode. Raises HandshakeFailed."""
        s = self.settings
        self._open()
        assert self._ser is not None
        self.counters["handshakes"] += 1
        try:
            try:
                self._switch_baud()
            except (DeviceTimeout, Nak):
                # The scanner may still run at the target rate from an earlier session (our 9600 is noise to it).
                self._ser.baudrate = s.baud
                self.transact(p.request_status())
            ok = self.transact(p.request_variant(180, s.resolution))
            if not ok.data or ok.data[0] != 1:
                raise HandshakeFailed(f"variant 180/{s.resolution} refused")
            self._expect_done(self.transact(p.request_installation_mode(), s.mode_timeout), "installation mode")
            config = self.transact(p.request_read_config()).data
            wrote = self.transact(p.request_write_config(p.config_with_unit(config[: p.CONFIG_LENGTH], s.unit)), s.mode_timeout)
            if not wrote.data or wrote.data[0] != 1:
                raise HandshakeFailed("configuration (unit) refused")
            self._expect_done(self.transact(p.request_continuous_mode(), s.mode_timeout), "continuous mode")
        except LmsError as exc:
            if isinstance(exc, HandshakeFailed):
                raise
            raise HandshakeFailed(str(exc)) from exc
        self.streaming = True
        self.device_lost = False
        self._last_scan = time.monotonic()

    def _switch_baud(self) -> None:
        assert self._ser is not None
        if self.settings.baud == 9600:
            self.transact(p.request_status())
            return
        # 1 s, not the 3 s of other mode changes: at a wrong rate, noise may hold an ACK byte and every retry waits this long.
        self._expect_done(self.transact(p.request_baud(self.settings.baud)), "baud switch")
        self._ser.baudrate = self.settings.baud
        time.sleep(self.settings.baud_switch_wait)

    @staticmethod
    def _expect_done(tg: p.Telegram, what: str) -> None:
        if not tg.data or tg.data[0] != 0:
            raise HandshakeFailed(f"{what} refused (reply {tg.data.hex()})")

    # --- streaming ---
    def poll_stream(self) -> None:
        """Read what has arrived; publish scans; detect silence."""
        ev = self._read_events(0.01)
        now = time.monotonic()
        for tg in ev.telegrams:
            if tg.code != p.REPLY_SCAN:
                continue
            status = p.decode_status(tg.status or 0)
            self.status = status
            if status.implausible:
                self.counters["implausible_scans"] += 1
            if status.level >= p.STATUS_ERROR:  # the scanner itself says the values are not to be trusted
                self.counters["status_errors"] += 1
                continue
            try:
                msg = scan_message(p.decode_scan(tg.data))
            except MalformedTelegram:
                self.counters["malformed"] += 1
                continue
            self.counters["scans"] += 1
            self._last_scan = now
            try:
                self.on_scan(msg)
            except Exception:  # a failing publisher must never stop the device loop
                self.counters["callback_errors"] += 1
                if self.counters["callback_errors"] in (1, 10, 100) or self.counters["callback_errors"] % 1000 == 0:  # rate-limited
                    log.exception("publishing a scan failed (%d so far)", self.counters["callback_errors"])
        if now - self._last_scan > self.settings.scan_timeout:
            self.counters["timeouts"] += 1
            self.counters["device_lost_events"] += 1
            self.streaming = False
            self.device_lost = True

    def run(self, stop: threading.Event) -> None:
        """The device loop; returns when ``stop`` is set. Never raises on device faults."""
        try:
            while not stop.is_set():
                if not self.streaming:
                    try:
                        self.handshake()
                    except (HandshakeFailed, serial.SerialException, OSError):
                        self.device_lost = True
                        self.close()
                        stop.wait(self.settings.reconnect_wait)
                    continue
                try:
                    self.poll_stream()
                except (serial.SerialException, OSError):
                    self.counters["device_lost_events"] += 1
                    self.streaming, self.device_lost = False, True
                    self.close()
        finally:
            self.close()
