"""Codec round trips and schema validation of every public message."""

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import codec, messages
from shared.exceptions import DecodeError, MessageError
from tests.foundation.strategies import valid_message

KEYS = sorted(messages.SCHEMAS)


def _same(a, b):
    if isinstance(b, np.ndarray):
        return np.allclose(np.asarray(a, dtype=float).ravel(), b.ravel(), rtol=0, atol=0)
    return a == b


@pytest.mark.parametrize("key", KEYS)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_round_trip_every_public_message(key, data):
    msg = data.draw(valid_message(key))
    decoded = messages.validate(key, codec.decode(codec.encode(msg)))
    for name, value in msg.items():
        assert _same(value, decoded[name]), (key, name)


def test_numpy_arrays_travel_as_flat_lists_and_come_back_shaped():
    T = np.arange(16.0).reshape(4, 4)
    msg = {"stamp": 1.0, "seq": 0, "tick": 3, "phase": "approach", "task": 0, "platform_target": np.array([1.0, 2.0]),
           "tool_target": T, "visual_servo": np.bool_(False)}
    raw = msgpack.unpackb(codec.encode(msg))
    assert raw["tool_target"] == list(range(16))
    back = messages.validate("coord/plan", codec.decode(codec.encode(msg)))
    assert back["tool_target"].shape == (4, 4) and np.array_equal(back["tool_target"], T)


def test_camera_image_becomes_an_array():
    img = np.random.default_rng(1).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    msg = {"stamp": 0.0, "seq": 1, "tick": None, "width": 8, "height": 6, "encoding": "bgr8", "data": img.tobytes(), "K": np.eye(3)}
    back = messages.validate("sensor/camera", codec.decode(codec.encode(msg)))
    assert np.array_equal(back["image"], img)


def good_odom(**over):
    msg = {"stamp": 0.5, "seq": 1, "tick": 10, "v_left": 0.1, "v_right": 0.2, "dist_left": 1.0, "dist_right": 1.1, "yaw_rate": 0.0, "pitch": 0.01}
    msg.update(over)
    return msg


@pytest.mark.parametrize(
    "msg, reason",
    [
        (good_odom(v_left=float("nan")), "not_finite"),
        (good_odom(v_left=float("inf")), "not_finite"),
        (good_odom(v_left="fast"), "wrong_type"),
        (good_odom(v_left=True), "wrong_type"),
        (good_odom(v_left=1e9), "out_of_range"),
        ({k: v for k, v in good_odom().items() if k != "pitch"}, "missing_field"),
        (good_odom(seq=-1), "out_of_range"),
        (good_odom(tick=1.5), "wrong_type"),
    ],
)
def test_bad_odometry_is_refused_with_its_reason(msg, reason):
    with pytest.raises(MessageError) as err:
        messages.validate("sensor/odom", msg)
    assert err.value.reason == reason


@pytest.mark.parametrize(
    "q, reason",
    [([0.0] * 6, "wrong_shape"), ([0.0] * 6 + [float("nan")], "not_finite"), ("abc", "wrong_type"), ([[0.0]] * 7, "wrong_shape"), (["a"] * 7, "wrong_type")],
)
def test_bad_joint_arrays(q, reason):
    msg = {"stamp": 0.0, "seq": 0, "tick": 0, "q": q, "qd": [0.0] * 7}
    with pytest.raises(MessageError) as err:
        messages.validate("sensor/joints", msg)
    assert err.value.reason == reason


def test_camera_with_wrong_byte_count_is_refused():
    msg = {"stamp": 0.0, "seq": 1, "tick": None, "width": 8, "height": 6, "encoding": "bgr8", "data": b"\0" * 10, "K": [0.0] * 9}
    with pytest.raises(MessageError) as err:
        messages.validate("sensor/camera", msg)
    assert err.value.reason == "wrong_shape"


def test_free_form_keys_refuse_non_finite_numbers():
    messages.validate("telemetry/x/y", {"a": 1.0, "b": [1, 2], "c": {"d": "e"}})
    with pytest.raises(MessageError) as err:
        messages.validate("health/x", {"a": {"b": math.nan}})
    assert err.value.reason == "not_finite"


def test_unknown_key_is_refused():
    with pytest.raises(MessageError) as err:
        messages.validate("sensor/teapot", {"stamp": 0.0, "seq": 0})
    assert err.value.reason == "unknown_key"


@given(st.binary(max_size=200))
@settings(max_examples=200, deadline=None)
def test_random_bytes_never_escape_as_anything_but_named_errors(blob):
    try:
        msg = codec.decode(blob)
    except DecodeError:
        return
    try:
        messages.validate("sensor/odom", msg)
    except MessageError:
        pass
