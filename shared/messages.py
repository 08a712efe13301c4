"""Schemas of the public keys (docs/messages.md) and their validation on receipt.

A schema lists the minimum fields of a key with their kind, shape and sane
range. ``validate`` checks a decoded map against it and returns a copy in which
array fields are numpy arrays of the schema's shape; anything wrong raises
``MessageError`` with a stable ``reason`` used to count drops. Fields beyond the
schema are kept as they are (the key space may grow by adding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared import keys, robot
from shared.exceptions import MessageError
from shared.kinematics import VELOCITY_LIMITS

MAX_PAYLOAD_BYTES = 4 * 1024 * 1024  # the largest legitimate message is a camera frame (~230 kB)
MAX_ARRAY_LEN = 4096  # no list field is longer (361 beams, 16 pose entries)


@dataclass(frozen=True)
class Field:
    """One field of a schema.

    kind: "float", "int", "bool", "str", "array", "bytes", "map", "any".
    shape: for arrays, the numpy shape (-1 for a free length).
    lo/hi: allowed range for numbers and every array element.
    optional: may be absent; nullable: may be None.
    """

    kind: str
    shape: tuple[int, ...] = ()
    lo: float = -math.inf
    hi: float = math.inf
    optional: bool = False
    nullable: bool = False
    limits: tuple[float, ...] | None = None  # arrays: a bound on |element i| (physical limits per joint)


F = Field
BIG = 1e6  # generic bound for positions, distances (m) and similar
SPEED = 100.0  # no speed in this system is anywhere near 100 m/s or rad/s
# Commands: the physical limits with a small margin, so a stranger's "max" is still a speed the
# robot is built for (and the simulator, the bridges and the safety layer clip below it).
LIMIT_MARGIN = 1.05
WHEEL_SPEED_MAX = 1.1 * (robot.V_MAX + robot.YAW_RATE_MAX * robot.WHEELBASE / 2.0) / (math.pi * robot.WHEEL_DIAMETER)  # rev/s
JOINT_SPEED_MAX = tuple(float(v) * LIMIT_MARGIN for v in VELOCITY_LIMITS)  # rad/s

HEADER = {
    "stamp": F("float", lo=-1e9, hi=1e12),
    "seq": F("int", lo=0),
    "tick": F("int", lo=0, nullable=True, optional=True),
    "src": F("str", optional=True),  # the publisher's session id (shared/authority.py)
}

SCHEMAS: dict[str, dict[str, Field]] = {
    keys.CLOCK: {
        "tick": F("int", lo=0),
        "dt": F("float", lo=1e-4, hi=10.0),
        "mode": F("str"),
    },
    keys.ODOM: {
        "v_left": F("float", lo=-SPEED, hi=SPEED),
        "v_right": F("float", lo=-SPEED, hi=SPEED),
        "dist_left": F("float", lo=-BIG, hi=BIG),
        "dist_right": F("float", lo=-BIG, hi=BIG),
        "yaw_rate": F("float", lo=-SPEED, hi=SPEED),
        "pitch": F("float", lo=-math.pi, hi=math.pi),
    },
    keys.SCAN: {
        "ranges": F("array", (-1,), lo=0.0, hi=1000.0),
        "angle_min": F("float", lo=-2 * math.pi, hi=2 * math.pi),
        "angle_increment": F("float", lo=1e-5, hi=1.0),
        "range_max": F("float", lo=0.1, hi=1000.0),
    },
    keys.JOINTS: {
        "q": F("array", (7,), lo=-2 * math.pi, hi=2 * math.pi),
        "qd": F("array", (7,), lo=-SPEED, hi=SPEED),
    },
    keys.CAMERA: {
        "width": F("int", lo=1, hi=4096),
        "height": F("int", lo=1, hi=4096),
        "encoding": F("str"),
        "data": F("bytes"),
        "K": F("array", (3, 3), lo=-1e5, hi=1e5),
    },
    keys.GRIPPER: {
        "opening": F("float", lo=0.0, hi=1.0),
        "holding": F("str", nullable=True),
    },
    keys.POSE: {
        "x": F("float", lo=-BIG, hi=BIG),
        "y": F("float", lo=-BIG, hi=BIG),
        "theta": F("float", lo=-4 * math.pi, hi=4 * math.pi),
        "cov": F("array", (3, 3), lo=-BIG, hi=BIG),
        "lines_matched": F("int", lo=0),
        "tracking": F("bool", optional=True),
    },
    keys.MARKER: {
        "visible": F("bool"),
        "u": F("float", lo=-1e5, hi=1e5),
        "v": F("float", lo=-1e5, hi=1e5),
        "area": F("float", lo=0.0, hi=1e8),
        "twist": F("array", (3,), lo=-SPEED, hi=SPEED),
        # the latency-compensated servo (shared/visual_servo.py); absent from older publishers
        "offset": F("array", (3,), lo=-BIG, hi=BIG, optional=True),
        "gains": F("array", (3,), lo=0.0, hi=100.0, optional=True),
        "max_speed": F("float", lo=0.0, hi=10.0, optional=True),
        "frame_stamp": F("float", lo=-1e9, hi=1e12, optional=True),
    },
    keys.WEIGHTS: {
        "w_mobile": F("float", lo=-1.0, hi=1.0),
        "w_acquisition": F("float", lo=-1.0, hi=1.0),
        "w_retract": F("float", lo=-1.0, hi=1.0),
    },
    keys.PLAN: {
        "phase": F("str"),
        "task": F("int", lo=-1, nullable=True),
        "platform_target": F("array", (2,), lo=-BIG, hi=BIG, nullable=True),
        "tool_target": F("array", (4, 4), lo=-BIG, hi=BIG, nullable=True),
        "visual_servo": F("bool"),
        "stop": F("bool", optional=True),
        "stop_reason": F("str", optional=True),
        # the heading facing the object at the platform target (shared/dynamics/arrival.py)
        "platform_heading": F("float", lo=-10.0, hi=10.0, optional=True, nullable=True),
        "task_name": F("str", optional=True, nullable=True),
        # one map per task: pick, picked, placed, failed, retries
        "tasks": F("any", optional=True),
    },
    keys.ROUTE: {
        "status": F("str"),
        "waypoints": F("array", (-1,), lo=-BIG, hi=BIG),  # x0, y0, x1, y1, ...: start to target
        "next": F("int", lo=-1),
        "length": F("float", lo=0.0, hi=BIG),
        "target": F("array", (2,), lo=-BIG, hi=BIG, nullable=True),
        "recoveries": F("int", lo=0),
        "replans": F("int", lo=0),
        "reason": F("str", optional=True),
    },
    keys.CMD_WHEELS: {
        "u_left": F("float", lo=-WHEEL_SPEED_MAX, hi=WHEEL_SPEED_MAX),
        "u_right": F("float", lo=-WHEEL_SPEED_MAX, hi=WHEEL_SPEED_MAX),
    },
    keys.CMD_ARM: {
        "qd": F("array", (7,), lo=-SPEED, hi=SPEED, limits=JOINT_SPEED_MAX),
    },
    keys.CMD_GRIPPER: {
        "close": F("bool"),
    },
    keys.TRUTH_STATE: {
        "x": F("float", lo=-BIG, hi=BIG),
        "y": F("float", lo=-BIG, hi=BIG),
        "theta": F("float", lo=-BIG, hi=BIG),
        "tool_pose": F("array", (4, 4), lo=-BIG, hi=BIG),
        "holding": F("str", nullable=True),
        "collision": F("bool"),
    },
    keys.TRUTH_EVENTS: {
        "kind": F("str"),
    },
}

# Free-form keys: any map of finite numbers, strings, bools, lists and maps.
FREE_FORM_PREFIXES = ("health/", "telemetry/", "alive/", "srv/")


def _check_number(name: str, value, spec: Field) -> float | int:
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise MessageError("wrong_type", f"{name} must be an int, got {type(value).__name__}")
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MessageError("wrong_type", f"{name} must be a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise MessageError("not_finite", f"{name} is {value}")
    if not spec.lo <= value <= spec.hi:
        raise MessageError("out_of_range", f"{name}={value} outside [{spec.lo}, {spec.hi}]")
    return value


def _check_array(name: str, value, spec: Field) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise MessageError("wrong_type", f"{name} must be a list of floats, got {type(value).__name__}")
    if len(value) > MAX_ARRAY_LEN:
        raise MessageError("too_large", f"{name} has {len(value)} elements")
    expected = int(np.prod(spec.shape)) if -1 not in spec.shape else None
    if expected is not None and len(value) != expected:
        raise MessageError("wrong_shape", f"{name} has {len(value)} elements, expected {expected} for {spec.shape}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MessageError("wrong_type", f"{name} holds non-numbers") from exc
    if arr.ndim != 1:
        raise MessageError("wrong_shape", f"{name} must be a flat list")
    if not np.all(np.isfinite(arr)):
        raise MessageError("not_finite", f"{name} holds NaN or inf")
    if arr.size and (arr.min() < spec.lo or arr.max() > spec.hi):
        raise MessageError("out_of_range", f"{name} outside [{spec.lo}, {spec.hi}]")
    if spec.limits is not None and np.any(np.abs(arr) > np.asarray(spec.limits)):
        raise MessageError("out_of_range", f"{name} beyond its per-element limits {[round(v, 3) for v in spec.limits]}")
    return arr.reshape(spec.shape)


def _check_free(name: str, value, depth: int = 0):
    if depth > 6:
        raise MessageError("too_large", f"{name} is nested too deeply")
    if isinstance(value, float) and not math.isfinite(value):
        raise MessageError("not_finite", f"{name} is {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_free(f"{name}.{k}", v, depth + 1)
    elif isinstance(value, (list, tuple)):
        if len(value) > MAX_ARRAY_LEN:
            raise MessageError("too_large", f"{name} has {len(value)} elements")
        for i, v in enumerate(value):
            _check_free(f"{name}[{i}]", v, depth + 1)


def _check_field(name: str, value, spec: Field):
    if value is None:
        if spec.nullable:
            return None
        raise MessageError("wrong_type", f"{name} is null")
    if spec.kind in ("float", "int"):
        return _check_number(name, value, spec)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise MessageError("wrong_type", f"{name} must be a bool, got {type(value).__name__}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise MessageError("wrong_type", f"{name} must be a string, got {type(value).__name__}")
        return value
    if spec.kind == "bytes":
        if not isinstance(value, (bytes, bytearray)):
            raise MessageError("wrong_type", f"{name} must be bytes, got {type(value).__name__}")
        return bytes(value)
    if spec.kind == "array":
        return _check_array(name, value, spec)
    _check_free(name, value)
    return value


def _check_camera(msg: dict) -> None:
    if msg["encoding"] != "bgr8":
        raise MessageError("wrong_type", f"encoding {msg['encoding']!r}, expected 'bgr8'")
    w, h, data = msg["width"], msg["height"], msg["data"]
    if len(data) != w * h * 3:
        raise MessageError("wrong_shape", f"data has {len(data)} bytes, expected {w}x{h}x3")
    msg["image"] = np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)


def validate(key_suffix: str, msg: dict) -> dict:
    """Check a decoded message of ``key_suffix`` and return it with typed arrays.

    Raises MessageError (reason, detail) when the message must be dropped.
    """
    if not isinstance(msg, dict):
        raise MessageError("wrong_type", f"message is a {type(msg).__name__}, expected a map")
    schema = SCHEMAS.get(key_suffix)
    if schema is None:
        if key_suffix.startswith(FREE_FORM_PREFIXES):
            _check_free(key_suffix, msg)
            return msg
        raise MessageError("unknown_key", f"no schema for {key_suffix!r}")
    out = dict(msg)
    for table in (HEADER, schema):
        for name, spec in table.items():
            if name not in msg:
                if spec.optional:
                    continue
                raise MessageError("missing_field", f"{key_suffix}: {name} is missing")
            out[name] = _check_field(f"{key_suffix}.{name}", msg[name], spec)
    if key_suffix == keys.CAMERA:
        _check_camera(out)
    return out

