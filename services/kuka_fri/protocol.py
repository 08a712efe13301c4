"""FRI 1.x datagram codec (docs/protocols.md, KUKA LWR 4 section). Pure: bytes <-> numpy records.

Little-endian, 4-byte aligned, float32. The layouts are numpy structured dtypes so
every field sits at the byte offset the KRC uses; ``itemsize`` checks the totals
(916-byte measurement, 376-byte command).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from services.kuka_fri.exceptions import BadDatagram

DEFAULT_PORT = 49938
MEASUREMENT_ID = 0x2006
COMMAND_ID = 0x1005
N_JOINTS = 7


class FriState(IntEnum):
    OFF = 0
    MON = 1
    CMD = 2


class FriQuality(IntEnum):
    UNACCEPTABLE = 0
    BAD = 1
    OK = 2
    PERFECT = 3


class CommandFlags(IntEnum):
    JOINT_POSITION = 0x0001
    JOINT_TORQUE = 0x0004
    JOINT_STIFFNESS = 0x0010
    JOINT_DAMPING = 0x0020
    CARTESIAN_POSE = 0x0100
    TCP_FORCE_TORQUE = 0x0400
    CARTESIAN_STIFFNESS = 0x1000
    CARTESIAN_DAMPING = 0x2000


HEADER = np.dtype([("sendSeqCount", "<u2"), ("reflSeqCount", "<u2"), ("packetSize", "<u2"), ("datagramId", "<u2")])
KRL = np.dtype([("realData", "<f4", 16), ("intData", "<i4", 16), ("boolData", "<u2"), ("fill", "<u2")])
INTERFACE = np.dtype([
    ("timestamp", "<f4"), ("state", "<u2"), ("quality", "<u2"),
    ("desiredMsrSampleTime", "<f4"), ("desiredCmdSampleTime", "<f4"), ("safetyLimits", "<f4"),
    ("answerRate", "<f4"), ("latency", "<f4"), ("jitter", "<f4"), ("missRate", "<f4"), ("missCounter", "<u4"),
])
ROBOT = np.dtype([("power", "<u2"), ("control", "<u2"), ("error", "<u2"), ("warning", "<u2"), ("temperature", "<f4", 7)])
DATA = np.dtype([
    ("msrJntPos", "<f4", 7), ("msrCartPos", "<f4", 12), ("cmdJntPos", "<f4", 7), ("cmdJntPosFriOffset", "<f4", 7),
    ("cmdCartPos", "<f4", 12), ("cmdCartPosFriOffset", "<f4", 12), ("msrJntTrq", "<f4", 7), ("estExtJntTrq", "<f4", 7),
    ("estExtTcpFT", "<f4", 6), ("jacobian", "<f4", 42), ("massMatrix", "<f4", 49), ("gravity", "<f4", 7),
])
MEASUREMENT = np.dtype([("head", HEADER), ("krl", KRL), ("intf", INTERFACE), ("robot", ROBOT), ("data", DATA)])
COMMAND_BODY = np.dtype([
    ("cmdFlags", "<u4"), ("jntPos", "<f4", 7), ("cartPos", "<f4", 12), ("addJntTrq", "<f4", 7), ("addTcpFT", "<f4", 6),
    ("jntStiffness", "<f4", 7), ("jntDamping", "<f4", 7), ("cartStiffness", "<f4", 6), ("cartDamping", "<f4", 6),
])
COMMAND = np.dtype([("head", HEADER), ("krl", KRL), ("cmd", COMMAND_BODY)])

MEASUREMENT_SIZE = MEASUREMENT.itemsize
COMMAND_SIZE = COMMAND.itemsize
assert MEASUREMENT_SIZE == 916 and COMMAND_SIZE == 376, (MEASUREMENT_SIZE, COMMAND_SIZE)


def parse_host_port(text: str) -> tuple[str, int]:
    """``"127.0.0.1:49938"`` -> ``("127.0.0.1", 49938)``. Raises ValueError."""
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise ValueError(f"{text!r} is not host:port (port 0..65535)")
    return host, int(port)


def new_measurement() -> np.ndarray:
    """A zeroed measurement record (0-d structured array) with its header's size and id set."""
    m = np.zeros((), dtype=MEASUREMENT)
    m["head"]["packetSize"] = MEASUREMENT_SIZE
    m["head"]["datagramId"] = MEASUREMENT_ID
    return m


def new_command() -> np.ndarray:
    c = np.zeros((), dtype=COMMAND)
    c["head"]["packetSize"] = COMMAND_SIZE
    c["head"]["datagramId"] = COMMAND_ID
    return c


def _decode(buf: bytes, dtype: np.dtype, ident: int) -> np.ndarray:
    if len(buf) != dtype.itemsize:
        raise BadDatagram(f"{len(buf)} bytes, expected {dtype.itemsize}")
    rec = np.frombuffer(buf, dtype=dtype).reshape(()).copy()
    if int(rec["head"]["datagramId"]) != ident:
        raise BadDatagram(f"datagramId 0x{int(rec['head']['datagramId']):04x}, expected 0x{ident:04x}")
    if int(rec["head"]["packetSize"]) != dtype.itemsize:
        raise BadDatagram(f"packetSize {int(rec['head']['packetSize'])}, expected {dtype.itemsize}")
    return rec


def decode_measurement(buf: bytes) -> np.ndarray:
    """Parse a 916-byte measurement datagram. Raises BadDatagram."""
    return _decode(buf, MEASUREMENT, MEASUREMENT_ID)


def decode_command(buf: bytes) -> np.ndarray:
    """Parse a 376-byte command datagram. Raises BadDatagram."""
    return _decode(buf, COMMAND, COMMAND_ID)


def encode(record: np.ndarray) -> bytes:
    return record.tobytes()


def mirrored_joint_positions(measurement: np.ndarray) -> np.ndarray:
    """commanded joint positions + FRI offset: what the remote sends back outside CMD mode (7,) float64."""
    d = measurement["data"]
    return d["cmdJntPos"].astype(float) + d["cmdJntPosFriOffset"].astype(float)


def build_answer(measurement: np.ndarray, send_seq: int, joint_positions: np.ndarray, flags: int = CommandFlags.JOINT_POSITION) -> np.ndarray:
    """The command datagram answering ``measurement``: own sequence counter, reflected counter, KRL echoed."""
    c = new_command()
    c["head"]["sendSeqCount"] = send_seq & 0xFFFF
    c["head"]["reflSeqCount"] = measurement["head"]["sendSeqCount"]
    c["krl"] = measurement["krl"]
    c["cmd"]["cmdFlags"] = flags
    c["cmd"]["jntPos"] = np.asarray(joint_positions, dtype=np.float32)
    return c
