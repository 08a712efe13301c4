"""LMS2xx telegram codec (docs/protocols.md, SICK LMS291 section). Pure: bytes in, bytes or typed values out.

Telegram: STX 0x02 | ADDR | LEN lo | LEN hi | CMD | data | [status] | CRC lo | CRC hi.
LEN counts CMD + data (+ status in replies); the frame is LEN + 6 bytes.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from services.sick_lms.exceptions import CrcMismatch, MalformedTelegram

STX = 0x02
ACK = 0x06
NAK = 0x15
HOST_ADDRESS = 0x00
REPLY_ADDRESS_FLAG = 0x80
MAX_LEN = 812  # largest payload the scanner sends (CMD + data + status)
INTER_BYTE_TIMEOUT = 0.035  # s; a longer silence inside a telegram means it is broken
REPLY_OFFSET = 0x80  # a reply's code is the request's + 0x80
UNKNOWN_COMMAND_REPLY = 0x92

CMD_MODE = 0x20
CMD_REQUEST_SCAN = 0x30
CMD_STATUS = 0x31
CMD_VARIANT = 0x3B
CMD_RESET = 0x10
CMD_READ_CONFIG = 0x74
CMD_WRITE_CONFIG = 0x77
REPLY_POWER_ON = 0x90
REPLY_SCAN = CMD_REQUEST_SCAN + REPLY_OFFSET  # 0xB0

MODE_INSTALLATION = 0x00
MODE_CONTINUOUS = 0x24
MODE_ON_REQUEST = 0x25
INSTALLATION_PASSWORD = b"SICK_LMS"

# Mode-change byte that switches the serial rate (reply at the old rate, then both switch).
BAUD_CODES = {9600: 0x42, 19200: 0x41, 38400: 0x40, 500000: 0x48}
BAUD_BY_CODE = {v: k for k, v in BAUD_CODES.items()}

# Variant resolution field, in hundredths of a degree.
RESOLUTION_CODES = {1.0: 100, 0.5: 50, 0.25: 25}
UNIT_CM = 0
UNIT_MM = 1
CONFIG_UNIT_BYTE = 7  # index of the unit in the configuration block
CONFIG_LENGTH = 32  # bytes of configuration we read and write back (LMS2xx block)
RANGE_MASK = 0x1FFF  # 8 m / 80 m measuring modes: bits 13-15 are field/dazzle flags


def crc16(data: bytes) -> int:
    """LMS2xx CRC-16 (generator 0x8005, each byte xor'ed with the previous one in the high byte)."""
    crc = 0
    prev = 0
    for b in data:
        if crc & 0x8000:
            crc = ((crc & 0x7FFF) << 1) ^ 0x8005
        else:
            crc = (crc << 1) & 0xFFFF
        crc ^= b | (prev << 8)
        prev = b
    return crc & 0xFFFF


def build_telegram(code: int, data: bytes = b"", address: int = HOST_ADDRESS) -> bytes:
    """Frame ``code`` + ``data`` as a telegram with its CRC (low byte first)."""
    body = bytes([code]) + bytes(data)
    if len(body) > MAX_LEN:
        raise MalformedTelegram(f"payload of {len(body)} bytes exceeds {MAX_LEN}")
    head = bytes([STX, address]) + struct.pack("<H", len(body)) + body
    return head + struct.pack("<H", crc16(head))


@dataclass(frozen=True)
class Telegram:
    """One checked telegram. ``payload`` is everything after CMD up to the CRC (data, and status in replies)."""

    address: int
    code: int
    payload: bytes

    @property
    def is_reply(self) -> bool:
        return bool(self.address & REPLY_ADDRESS_FLAG)

    @property
    def status(self) -> int | None:
        """The status byte of a reply (its last payload byte)."""
        return self.payload[-1] if self.is_reply and self.payload else None

    @property
    def data(self) -> bytes:
        """The data of a reply without its status byte (requests: the whole payload)."""
        return self.payload[:-1] if self.is_reply and self.payload else self.payload


def parse_telegram(frame: bytes) -> Telegram:
    """Check and split one complete frame (STX .. CRC)."""
    if len(frame) < 7 or frame[0] != STX:
        raise MalformedTelegram(f"frame of {len(frame)} bytes starting {frame[:1].hex()} is not a telegram")
    length = struct.unpack_from("<H", frame, 2)[0]
    if length < 1 or length > MAX_LEN or len(frame) != length + 6:
        raise MalformedTelegram(f"LEN {length} does not fit a frame of {len(frame)} bytes")
    expected = crc16(frame[:-2])
    got = struct.unpack_from("<H", frame, len(frame) - 2)[0]
    if expected != got:
        raise CrcMismatch(f"CRC {got:04x}, expected {expected:04x}")
    return Telegram(address=frame[1], code=frame[4], payload=bytes(frame[5:-2]))


@dataclass
class StreamEvents:
    """What one ``TelegramStream.feed`` call produced, in arrival order."""

    telegrams: list[Telegram] = field(default_factory=list)
    acks: int = 0
    naks: int = 0
    garbage_bytes: int = 0
    crc_errors: int = 0


class TelegramStream:
    """Re-synchronising byte-stream splitter: finds STX, checks LEN and CRC, skips garbage.

    ACK/NAK bytes between telegrams are reported, not treated as garbage. On a CRC
    error the parser drops only the STX byte and searches again, so a fake STX
    inside garbage cannot swallow the next real telegram.
    """

    def __init__(self, expect_address: int | None = None) -> None:
        self._buf = bytearray()
        self._expect_address = expect_address

    def reset(self) -> None:
        self._buf.clear()

    def discard_pending(self) -> int:
        """Drop a telegram begun but not finished (the line went quiet mid-telegram); returns the bytes dropped."""
        n = len(self._buf)
        self._buf.clear()
        return n

    @property
    def pending(self) -> int:
        """Bytes held that do not yet form a complete telegram."""
        return len(self._buf)

    def feed(self, chunk: bytes) -> StreamEvents:
        self._buf.extend(chunk)
        ev = StreamEvents()
        buf = self._buf
        while buf:
            b = buf[0]
            if b != STX:
                if b == ACK:
                    ev.acks += 1
                elif b == NAK:
                    ev.naks += 1
                else:
                    ev.garbage_bytes += 1
                del buf[0]
                continue
            if len(buf) < 4:
                break
            length = buf[2] | (buf[3] << 8)
            address_ok = self._expect_address is None or buf[1] == self._expect_address
            if length < 1 or length > MAX_LEN or not address_ok:
                ev.garbage_bytes += 1
                del buf[0]
                continue
            if len(buf) < length + 6:
                break
            frame = bytes(buf[: length + 6])
            try:
                ev.telegrams.append(parse_telegram(frame))
            except CrcMismatch:
                ev.crc_errors += 1
                del buf[0]
                continue
            del buf[: length + 6]
        return ev


# --- requests ----------------------------------------------------------------


def request_installation_mode() -> bytes:
    return build_telegram(CMD_MODE, bytes([MODE_INSTALLATION]) + INSTALLATION_PASSWORD)


def request_continuous_mode() -> bytes:
    return build_telegram(CMD_MODE, bytes([MODE_CONTINUOUS]))


def request_on_request_mode() -> bytes:
    return build_telegram(CMD_MODE, bytes([MODE_ON_REQUEST]))


def request_baud(baud: int) -> bytes:
    if baud not in BAUD_CODES:
        raise MalformedTelegram(f"baud {baud} not one of {sorted(BAUD_CODES)}")
    return build_telegram(CMD_MODE, bytes([BAUD_CODES[baud]]))


def request_scan() -> bytes:
    return build_telegram(CMD_REQUEST_SCAN, b"\x01")


def request_status() -> bytes:
    return build_telegram(CMD_STATUS)


def request_variant(angle_deg: int, resolution_deg: float) -> bytes:
    if angle_deg not in (100, 180) or resolution_deg not in RESOLUTION_CODES:
        raise MalformedTelegram(f"variant {angle_deg} deg / {resolution_deg} deg unknown")
    if resolution_deg == 0.25 and angle_deg != 100:
        raise MalformedTelegram("0.25 deg resolution exists only with the 100 deg variant")
    return build_telegram(CMD_VARIANT, struct.pack("<HH", angle_deg, RESOLUTION_CODES[resolution_deg]))


def request_read_config() -> bytes:
    return build_telegram(CMD_READ_CONFIG)


def request_write_config(config: bytes) -> bytes:
    return build_telegram(CMD_WRITE_CONFIG, bytes(config))


def config_with_unit(config: bytes, unit: int) -> bytes:
    """The configuration block with its unit byte set (0 cm, 1 mm)."""
    if len(config) <= CONFIG_UNIT_BYTE:
        raise MalformedTelegram(f"configuration of {len(config)} bytes has no unit byte")
    out = bytearray(config)
    out[CONFIG_UNIT_BYTE] = unit
    return bytes(out)


# --- replies -----------------------------------------------------------------


def reply_code(request_code: int) -> int:
    return (request_code + REPLY_OFFSET) & 0xFF


def build_reply(request_code: int, data: bytes = b"", status: int = 0x00) -> bytes:
    """A scanner reply telegram (address 0x80, code + 0x80, trailing status byte)."""
    return build_telegram(reply_code(request_code), bytes(data) + bytes([status]), address=REPLY_ADDRESS_FLAG)


class ScannerStatus(NamedTuple):
    """A reply's status byte: level 0 none, 1 info, 2 warning, 3 error, 4 fatal; two flags."""

    level: int
    implausible: bool
    pollution: bool


def decode_status(status: int) -> ScannerStatus:
    return ScannerStatus(level=status & 0x07, implausible=bool(status & 0x40), pollution=bool(status & 0x80))


STATUS_ERROR = 3  # levels from here on make a scan untrustworthy


@dataclass(frozen=True)
class Scan:
    """One decoded 0xB0 scan.

    ranges: (N,) metres, right to left; flags: (N,) the bits 13-15 of each value;
    unit_m: metres per count; partial_index: bits 11-12 of the info word;
    telegram_index: the scanner's counter.
    """

    ranges: np.ndarray
    flags: np.ndarray
    unit_m: float
    partial_index: int
    telegram_index: int


def encode_scan_data(counts: np.ndarray, unit: int = UNIT_CM, flags: np.ndarray | None = None, telegram_index: int = 0) -> bytes:
    """Data of a 0xB0 reply (without the status byte): info, N values, telegram index."""
    counts = np.asarray(counts, dtype=np.uint16)
    n = counts.size
    values = counts & RANGE_MASK
    if flags is not None:
        values = values | (np.asarray(flags, dtype=np.uint16) << 13)
    info = (n & 0x3FF) | ((unit & 0x3) << 14)
    return struct.pack("<H", info) + values.astype("<u2").tobytes() + bytes([telegram_index & 0xFF])


def decode_scan(data: bytes) -> Scan:
    """Decode the data of a 0xB0 reply (status byte already removed).

    Accepts the layout with or without the optional real-time index byte.
    """
    if len(data) < 3:
        raise MalformedTelegram(f"scan reply of {len(data)} bytes")
    info = struct.unpack_from("<H", data, 0)[0]
    n = info & 0x3FF
    unit = (info >> 14) & 0x3
    extra = len(data) - 2 - 2 * n
    if extra not in (1, 2):
        raise MalformedTelegram(f"scan reply claims {n} values but carries {len(data)} bytes")
    raw = np.frombuffer(data, dtype="<u2", count=n, offset=2)
    if unit == UNIT_CM:
        unit_m = 0.01
    elif unit == UNIT_MM:
        unit_m = 0.001
    else:
        raise MalformedTelegram(f"scan unit code {unit} unknown")
    return Scan(
        ranges=(raw & RANGE_MASK).astype(float) * unit_m,
        flags=(raw >> 13).astype(np.uint8),
        unit_m=unit_m,
        partial_index=(info >> 11) & 0x3,
        telegram_index=data[-1],
    )


def scan_geometry(n_values: int) -> tuple[float, float]:
    """(angle_min, angle_increment) in rad for a scan of ``n_values`` beams.

    181 / 361 values span 180 deg from -pi/2; 101 / 201 / 401 span 100 deg from -50 deg.
    """
    if n_values in (181, 361):
        span = math.pi
    elif n_values in (101, 201, 401):
        span = math.radians(100.0)
    else:
        raise MalformedTelegram(f"{n_values} values fit no LMS variant")
    return -span / 2.0, span / (n_values - 1)


def values_for_variant(angle_deg: int, resolution_deg: float) -> int:
    return int(round(angle_deg / resolution_deg)) + 1


def wire_seconds(n_bytes: int, baud: int) -> float:
    """Time ``n_bytes`` take on an 8N1 line (10 bits a byte)."""
    return n_bytes * 10.0 / baud
