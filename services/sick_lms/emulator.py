"""SICK LMS291 emulator on a pseudo-terminal, with faults on demand.

The bridge opens the pty's slave path with pyserial; the emulator speaks LMS2xx
telegrams on the master. A pty has no real baud rate, so the emulator paces every
byte it sends to its current baud (10 bits a byte), and limits scans to the mirror
rate of the variant (75 Hz at 1 deg, 32 Hz at 0.5 deg): scans/s measured through
the emulator therefore mean what they would on the wire.

Run as its own process: ``python -m services.sick_lms.emulator``. It prints
``READY <slave path>`` on stdout, then reads fault commands on stdin, one a line:
``garbage N``, ``bad_crc N``, ``nak N``, ``drop N``, ``truncate N``, ``status 0xNN`` (scan status byte), ``stop``, ``resume``, ``reset``,
``quit``.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import struct
import sys
import termios
import threading
import time
import tty
from dataclasses import dataclass, field

import numpy as np

from services.sick_lms import protocol as p
from shared.emulation import ThreadedEmulator, serve_fault_commands

MIRROR_HZ = {1.0: 75.0, 0.5: 32.0, 0.25: 32.0}  # scans/s the mirror allows per resolution
PACE_CHUNK = 32  # bytes written between pacing sleeps: small enough to keep gaps << 35 ms
POWER_ON_BAUD = 9600
TRUNCATE_PAUSE = 0.2  # s of silence after a truncated telegram: well beyond the 35 ms inter-byte limit
# termios speed codes -> baud; a pty master sees the speed the bridge set on the slave.
TERMIOS_BAUD = {termios.B9600: 9600, termios.B19200: 19200, termios.B38400: 38400, termios.B500000: 500000}


@dataclass
class Faults:
    """Pending faults; each counter is consumed by the telegrams it spoils."""

    garbage: int = 0  # bytes of garbage to send before the next telegram
    bad_crc: int = 0  # telegrams to send with a wrong CRC
    nak: int = 0  # requests to answer with NAK only
    drop: int = 0  # telegrams (replies or scans) not sent at all
    truncate: int = 0  # telegrams cut after half their bytes, then 50 ms of silence
    stopped: bool = False  # the device answers nothing and streams nothing
    scan_status: int = 0x00  # status byte of every scan (``status 0xNN``: pollution 0x80, error 0x03 ...)


@dataclass
class LmsState:
    baud: int = POWER_ON_BAUD
    angle_deg: int = 180
    resolution_deg: float = 1.0
    installation: bool = False
    streaming: bool = False
    config: bytearray = field(default_factory=lambda: bytearray(p.CONFIG_LENGTH))
    telegram_index: int = 0

    @property
    def unit(self) -> int:
        return self.config[p.CONFIG_UNIT_BYTE]


def synthetic_counts(n: int, unit: int, t: float) -> np.ndarray:
    """A room-like scan: a wall 3 m ahead and 2 m to each side, with a slowly moving bump."""
    angles = np.linspace(-math.pi / 2, math.pi / 2, n)
    with np.errstate(divide="ignore"):
        ahead = np.where(np.cos(angles) > 1e-6, 3.0 / np.maximum(np.cos(angles), 1e-6), np.inf)
        side = np.where(np.abs(np.sin(angles)) > 1e-6, 2.0 / np.maximum(np.abs(np.sin(angles)), 1e-6), np.inf)
    r = np.minimum(np.minimum(ahead, side), 7.9)
    r = r - 0.3 * np.exp(-(((angles - 0.5 * math.sin(0.5 * t)) / 0.1) ** 2))
    scale = 100.0 if unit == p.UNIT_CM else 1000.0
    return np.clip(np.round(r * scale), 0, p.RANGE_MASK).astype(np.uint16)


class LmsDevice:
    """The scanner's command handling: telegram in, bytes out. No I/O, no clock."""

    def __init__(self) -> None:
        self.state = LmsState()
        self.pending_baud: int | None = None  # switch after the current reply has gone out

    def power_on(self) -> None:
        self.state = LmsState()
        self.pending_baud = None

    def handle(self, tg: p.Telegram) -> bytes:
        """Reply telegram (without the ACK byte) to one request."""
        s = self.state
        code, data = tg.code, tg.payload
        if code == p.CMD_MODE and data:
            mode = data[0]
            if mode == p.MODE_INSTALLATION:
                ok = data[1:] == p.INSTALLATION_PASSWORD
                s.installation = ok
                s.streaming = False
                return p.build_reply(code, b"\x00" if ok else b"\x01")
            if mode == p.MODE_CONTINUOUS:
                s.streaming, s.installation = True, False
                return p.build_reply(code, b"\x00")
            if mode == p.MODE_ON_REQUEST:
                s.streaming, s.installation = False, False
                return p.build_reply(code, b"\x00")
            if mode in p.BAUD_BY_CODE:
                self.pending_baud = p.BAUD_BY_CODE[mode]
                return p.build_reply(code, b"\x00")
            return p.build_reply(code, b"\x01")
        if code == p.CMD_VARIANT and len(data) == 4:
            angle, res = struct.unpack("<HH", data)
            res_deg = {v: k for k, v in p.RESOLUTION_CODES.items()}.get(res)
            ok = angle in (100, 180) and res_deg is not None and not (res_deg == 0.25 and angle != 100)
            if ok and res_deg is not None:
                s.angle_deg, s.resolution_deg = angle, res_deg
            return p.build_reply(code, bytes([1 if ok else 0]) + data)
        if code == p.CMD_REQUEST_SCAN:
            return self.scan_telegram(0.0)
        if code == p.CMD_STATUS:
            return p.build_reply(code, b"LMS291;emulated")
        if code == p.CMD_READ_CONFIG:
            return p.build_reply(code, bytes(s.config))
        if code == p.CMD_WRITE_CONFIG:
            ok = s.installation and len(data) == p.CONFIG_LENGTH
            if ok:
                s.config[:] = data
            return p.build_reply(code, bytes([1 if ok else 0]) + bytes(s.config))
        if code == p.CMD_RESET:
            self.power_on()
            return p.build_reply(code)
        return p.build_reply(p.UNKNOWN_COMMAND_REPLY - p.REPLY_OFFSET, bytes([code]))

    def scan_telegram(self, t: float, status: int = 0x00) -> bytes:
        s = self.state
        n = p.values_for_variant(s.angle_deg, s.resolution_deg)
        s.telegram_index = (s.telegram_index + 1) & 0xFF
        data = p.encode_scan_data(synthetic_counts(n, s.unit, t), unit=s.unit, telegram_index=s.telegram_index)
        return p.build_reply(p.CMD_REQUEST_SCAN, data, status=status)

    def scan_period(self) -> float:
        return 1.0 / MIRROR_HZ[self.state.resolution_deg]


class LmsEmulator(ThreadedEmulator):
    """A ``LmsDevice`` on a pty master, paced to its baud, streaming when asked. Runs a thread."""

    def __init__(self) -> None:
        self.device = LmsDevice()
        self.faults = Faults()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo or line discipline before the bridge opens it
        self.path = os.ttyname(self._slave)
        self._stream = p.TelegramStream(expect_address=p.HOST_ADDRESS)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_free = 0.0  # monotonic time at which the line is free again
        self._rng = np.random.default_rng(1)
        self.scans_sent = 0
        self.garbled_rx = 0  # bytes the host sent at a rate the device is not listening at

    # --- fault injection (thread-safe) ---
    def inject(self, command: str) -> None:
        """Apply one fault command (``garbage N``, ``bad_crc N``, ``nak N``, ``drop N``, ``stop``, ``resume``, ``reset``)."""
        parts = command.split()
        if not parts:
            return
        name = parts[0]
        count = int(parts[1], 0) if len(parts) > 1 else 1
        with self._lock:
            if name in ("garbage", "bad_crc", "nak", "drop", "truncate"):
                setattr(self.faults, name, getattr(self.faults, name) + count)
            elif name == "status":
                self.faults.scan_status = count
            elif name == "stop":
                self.faults.stopped = True
            elif name == "resume":
                self.faults.stopped = False
            elif name == "reset":
                self.device.power_on()
            else:
                raise ValueError(f"unknown fault command {command!r}")

    thread_name = "lms-emulator"

    def _release(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1


    # --- line ---
    def _send(self, telegram: bytes, ack: bool) -> None:
        with self._lock:
            f = self.faults
            garbage = b""
            if f.garbage:
                garbage = self._rng.integers(0x30, 0x7F, f.garbage, dtype=np.uint8).tobytes()  # never STX/ACK/NAK
                f.garbage = 0
            if f.drop:
                f.drop -= 1
                telegram = b""
            elif f.bad_crc and telegram:
                f.bad_crc -= 1
                telegram = telegram[:-2] + bytes([telegram[-2] ^ 0xFF, telegram[-1]])
            pause = 0.0
            if f.truncate and telegram:
                f.truncate -= 1
                telegram, pause = telegram[: len(telegram) // 2], TRUNCATE_PAUSE
            baud = self.device.state.baud
        self._write_paced((bytes([p.ACK]) if ack else b"") + garbage + telegram, baud)
        if pause:
            time.sleep(pause)

    def host_baud(self) -> int | None:
        """The rate the bridge set on its end of the pty (None if not a known LMS rate)."""
        try:
            return TERMIOS_BAUD.get(termios.tcgetattr(self._master)[4])
        except termios.error:
            return None

    def _write_paced(self, data: bytes, baud: int) -> None:
        if self.host_baud() != baud:  # a rate mismatch reaches the host as noise
            data = self._rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
        per_byte = 10.0 / baud
        for i in range(0, len(data), PACE_CHUNK):
            chunk = data[i : i + PACE_CHUNK]
            now = time.monotonic()
            start = max(now, self._next_free)
            self._next_free = start + len(chunk) * per_byte
            if start > now:
                time.sleep(start - now)
            os.write(self._master, chunk)
        wait = self._next_free - time.monotonic()
        if wait > 0:
            time.sleep(wait)

    def _run(self) -> None:
        t0 = time.monotonic()
        next_scan = t0
        while not self._stop.is_set():
            timeout = max(0.0, min(0.005, next_scan - time.monotonic()))
            ready, _, _ = select.select([self._master], [], [], timeout)
            if ready:
                try:
                    chunk = os.read(self._master, 4096)
                except OSError:
                    chunk = b""  # slave closed: keep serving for the next opener
                    time.sleep(0.01)
                if self.faults.stopped:
                    continue
                if chunk and self.host_baud() != self.device.state.baud:
                    self.garbled_rx += len(chunk)  # the UART sees framing errors, no telegram
                    continue
                for tg in self._stream.feed(chunk).telegrams:
                    self._answer(tg)
            now = time.monotonic()
            if self.device.state.streaming and not self.faults.stopped and now >= next_scan:
                self._send(self.device.scan_telegram(now - t0, self.faults.scan_status), ack=False)
                self.scans_sent += 1
                next_scan = max(next_scan + self.device.scan_period(), time.monotonic())

    def _answer(self, tg: p.Telegram) -> None:
        with self._lock:
            if self.faults.nak:
                self.faults.nak -= 1
                nak = True
            else:
                nak = False
        if nak:
            self._write_paced(bytes([p.NAK]), self.device.state.baud)
            return
        reply = self.device.handle(tg)
        self._send(reply, ack=True)
        if self.device.pending_baud is not None:
            self.device.state.baud, self.device.pending_baud = self.device.pending_baud, None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="SICK LMS291 emulator on a pty")
    parser.parse_args(argv)
    with LmsEmulator() as emu:
        return serve_fault_commands(emu, emu.path)


if __name__ == "__main__":
    sys.exit(main())
