"""Hypothesis strategies that build valid messages for every public key from its schema."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from shared.messages import HEADER, SCHEMAS, Field

CAMERA_W, CAMERA_H = 8, 6


def _bounded(spec: Field, default: float = 1e3) -> tuple[float, float]:
    lo = spec.lo if math.isfinite(spec.lo) else -default
    hi = spec.hi if math.isfinite(spec.hi) else default
    return max(lo, -default), min(hi, default)


def field_strategy(name: str, spec: Field):
    if spec.kind == "float":
        lo, hi = _bounded(spec)
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    if spec.kind == "int":
        lo, hi = _bounded(spec, 10**6)
        return st.integers(int(lo), int(hi))
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "str":
        return st.text(max_size=12)
    if spec.kind == "bytes":
        return st.binary(max_size=16)
    if spec.kind == "array":
        lo, hi = _bounded(spec)
        if spec.limits is not None:  # per-element limits: within the tightest of them
            lo, hi = max(lo, -min(spec.limits)), min(hi, min(spec.limits))
        n = int(np.prod(spec.shape)) if -1 not in spec.shape else None
        elems = st.floats(lo, hi, allow_nan=False, allow_infinity=False, width=64)
        return st.lists(elems, min_size=n or 0, max_size=n or 400)
    return st.dictionaries(st.text(max_size=5), st.integers(-5, 5), max_size=3)


@st.composite
def valid_message(draw, key: str) -> dict:
    msg = {}
    for table in (HEADER, SCHEMAS[key]):
        for name, spec in table.items():
            if spec.optional and draw(st.booleans()):
                continue
            if spec.nullable and draw(st.booleans()):
                msg[name] = None
                continue
            msg[name] = draw(field_strategy(name, spec))
    if key == "sensor/camera":
        msg.update(width=CAMERA_W, height=CAMERA_H, encoding="bgr8", data=draw(st.binary(min_size=CAMERA_W * CAMERA_H * 3, max_size=CAMERA_W * CAMERA_H * 3)))
    return msg
