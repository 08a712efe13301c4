"""The pure conversion mobman → Foxglove (shared/foxglove_convert.py) and the recording tap, without Zenoh."""

from __future__ import annotations

import importlib
import json
import math
from pathlib import Path

import cv2
import jsonschema
import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from shared import foxglove_convert as fc
from shared import kinematics, robot
from shared.foxglove_tap import FoxgloveTap
from shared.recording import RecordingWriter, iter_messages, read_recording
from shared.scenario import DEFAULT_SCENARIO, load_scenario

SC = load_scenario(DEFAULT_SCENARIO)


def _rot(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _from_quat(x, y, z, w) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def dec(out: fc.Out):
    """An Out as an independent reader sees it: the protobuf bytes decoded by Foxglove's own classes, or the JSON."""
    if isinstance(out.message, dict):
        return json.loads(fc.encode(out))
    name = fc.PROTOBUF_CHANNELS[out.topic].get_schema().name.split(".")[-1]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name).FromString(fc.encode(out))


def decoded(outs: list[fc.Out]) -> dict:
    return {o.topic: dec(o) for o in outs}


angle = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(angle, angle, angle)
def test_quaternion_round_trip(rx, ry, rz):
    R = _rot(rx, ry, rz)
    q = fc.quaternion_from_matrix(R)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    assert q[3] >= 0.0
    np.testing.assert_allclose(_from_quat(*q), R, atol=1e-9)


def _truth(stamp=1.0, x=1.0, y=3.0, theta=0.3, q=robot.ARM_HOME) -> dict:
    T = robot.arm_base_in_world(x, y, theta) @ kinematics.tool_pose(np.asarray(q))
    return {"stamp": stamp, "seq": 1, "tick": 20, "x": x, "y": y, "theta": theta, "q": list(q), "gripper_opening": 0.05,
            "tool_pose": T.ravel().tolist(), "holding": None, "collision": False,
            "objects": {"bottle": [3.68, 3.0, 0.75]}, "movers": []}


def test_truth_gives_a_transform_chain_to_the_true_tool_pose():
    conv = fc.Converter(SC)
    outs = decoded(conv.convert("truth/state", _truth()))
    assert {"/world", "/pose/true", "/world/objects", "/tf", "/robot"} <= set(outs)
    by_child = {t.child_frame_id: t for t in outs["/tf"].transforms}
    T, frame = np.eye(4), "camera"
    while frame != "world":
        t = by_child[frame]
        M = np.eye(4)
        M[:3, :3] = _from_quat(t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
        M[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
        T, frame = M @ T, t.parent_frame_id
    expected = np.asarray(_truth()["tool_pose"]).reshape(4, 4) @ robot.camera_in_tool()
    np.testing.assert_allclose(T, expected, atol=1e-9)
    fingers = next(e for e in outs["/robot"].entities if e.id == "robot/gripper").cubes
    assert abs(fingers[0].pose.position.y - fingers[1].pose.position.y) == pytest.approx(0.05 + 0.012)  # opening + a finger


def test_scan_image_marker_and_pose():
    conv = fc.Converter(None)
    scan = conv.convert("sensor/scan", {"stamp": 2.5, "ranges": [1.0] * 181, "angle_min": -math.pi / 2,
                                        "angle_increment": math.pi / 180, "range_max": 8.0})[0]
    scan = dec(scan)
    assert len(scan.ranges) == 181 and scan.end_angle == pytest.approx(math.pi / 2) and scan.timestamp.seconds == 2
    img = np.zeros((240, 320, 3), np.uint8)
    img[100:140, 150:170] = (0, 255, 0)
    outs = conv.convert("sensor/camera", {"stamp": 2.5, "width": 320, "height": 240, "encoding": "bgr8", "data": img.tobytes(),
                                          "K": robot.camera_matrix().ravel().tolist()})
    jpeg = decoded(outs)["/camera/image"]
    image = cv2.imdecode(np.frombuffer(jpeg.data, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3) and image[120, 160, 1] > 200
    ann = conv.convert("perception/marker", {"stamp": 2.5, "visible": True, "u": 160.0, "v": 120.0, "area": 800.0,
                                             "twist": [0, 0, 0]})[0]
    ann = dec(ann)
    assert ann.circles[0].position.x == 160.0 and ann.circles[0].diameter == pytest.approx(2 * math.sqrt(800 / math.pi))
    not_seen = dec(conv.convert("perception/marker", {"stamp": 2.5, "visible": False})[0])  # u, v, area absent: fine
    assert not not_seen.circles and not_seen.texts[0].text == "no marker"
    cov = np.diag([0.04, 0.01, 0.001])
    outs = decoded(conv.convert("state/pose", {"stamp": 2.5, "x": 1.0, "y": 2.0, "theta": 0.0,
                                                                     "cov": cov.ravel().tolist(), "lines_matched": 3}))
    ellipse = outs["/pose/covariance"].entities[0].cylinders[0]
    assert (ellipse.size.x, ellipse.size.y) == pytest.approx((2 * 2 * 0.2, 2 * 2 * 0.1))  # 2 sigma each side
    assert outs["/pose/estimated"].pose.position.x == 1.0
    # Without truth, the robot is drawn on the estimate with the measured joints.
    outs = decoded(conv.convert("sensor/joints", {"stamp": 2.5, "q": list(robot.ARM_HOME), "qd": [0] * 7}))
    base = next(t for t in outs["/tf"].transforms if t.child_frame_id == "base")
    assert (base.translation.x, base.translation.y) == (1.0, 2.0)


def test_weights_and_mission_follow_their_json_schemas_with_missing_optional_fields():
    conv = fc.Converter(None)
    top = conv.convert("coord/weights", {"stamp": 1.0, "tick": 20, "w_mobile": 0.9, "w_acquisition": 0.0, "w_retract": 1.0})[0]
    jsonschema.validate(top.message, fc.JSON_CHANNELS["/weights/top"])
    assert top.message["w"] == {"mobile": 0.9, "acquisition": 0.0, "retract": 1.0} and top.message["alpha"] == {}
    plat = conv.convert("telemetry/platform_control/state", {"stamp": 1.0, "mode": "run", "w_tar": 0.5, "w_obs": -0.2,
                                                             "alpha_tar": 0.3, "gamma_tar_obs": 0.1, "new_field": "x"})[0]
    jsonschema.validate(plat.message, fc.JSON_CHANNELS["/weights/platform"])
    assert plat.message["gamma"] == {"target_obstacle": 0.1}
    outs = conv.convert("coord/plan", {"stamp": 1.0, "phase": "approach", "task": 0, "platform_target": [3.0, 3.0],
                                       "tool_target": None, "visual_servo": False})
    jsonschema.validate(outs[0].message, fc.JSON_CHANNELS["/mission"])
    assert dec(outs[1]).entities[0].spheres[0].pose.position.x == 3.0


def test_route_is_drawn_when_there_and_cleared_when_empty():
    conv = fc.Converter(None)
    line = conv.convert("plan/route", {"stamp": 1.0, "waypoints": [[1, 1], [2, 1.5], {"x": 3, "y": 2}, ["bad"]]})[0]
    line = dec(line)
    assert [(p.x, p.y) for p in line.entities[0].lines[0].points] == [(1, 1), (2, 1.5), (3, 2)]
    cleared = dec(conv.convert("plan/route", {"stamp": 1.0})[0])
    assert cleared.deletions[0].id == "plan/route" and not cleared.entities
    # platform_control's plan/route: waypoints flat, x0, y0, x1, y1, ... (shared/messages.py)
    flat = dec(conv.convert("plan/route", {"stamp": 2.0, "status": "following", "waypoints": np.array([1.0, 3.0, 2.5, 3.5, 4.0, 3.0]),
                                           "next": 1, "length": 3.2, "target": [4.0, 3.0], "recoveries": 0, "replans": 0})[0])
    assert [(p.x, p.y) for p in flat.entities[0].lines[0].points] == [(1.0, 3.0), (2.5, 3.5), (4.0, 3.0)]


@pytest.mark.parametrize("key, msg", [
    ("sensor/scan", {"stamp": 1.0, "angle_min": 0.0, "angle_increment": 0.1}),
    ("sensor/scan", {"stamp": 1.0, "ranges": [1.0, float("nan")], "angle_min": 0.0, "angle_increment": 0.1}),
    ("sensor/camera", {"stamp": 1.0, "width": 320, "height": 240, "encoding": "bgr8", "data": b"short"}),
    ("state/pose", {"stamp": 1.0, "y": 1.0, "theta": 0.0}),
    ("sensor/joints", {"stamp": 1.0, "q": [0.0] * 6}),
])
def test_a_message_missing_what_it_needs_is_a_conversion_error(key, msg):
    with pytest.raises(fc.ConversionError):
        fc.Converter(None).convert(key, msg)


def test_unknown_keys_and_world_resend():
    conv = fc.Converter(SC)
    assert [o.topic for o in conv.convert("clock", {"stamp": 0.0})] == ["/world"]
    assert conv.convert("clock", {"stamp": 0.5}) == []  # within WORLD_EVERY_S
    assert [o.topic for o in conv.convert("clock", {"stamp": 1.0})] == ["/world"]


def test_tap_writes_decodable_foxglove_channels_and_readers_skip_them(tmp_path):
    path = tmp_path / "t.mcap"
    writer = RecordingWriter(path, {"robot": "mm1"})
    tap = FoxgloveTap(writer, "mm1", SC)
    msgs = [("mobman/mm1/truth/state", _truth(stamp=0.05 * k)) for k in range(5)]
    msgs += [("mobman/mm1/sensor/scan", {"stamp": 0.05, "ranges": [2.0] * 181, "angle_min": -math.pi / 2,
                                         "angle_increment": math.pi / 180, "range_max": 8.0}),
             ("mobman/mm1/coord/weights", {"stamp": 0.05, "tick": 1, "w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}),
             ("mobman/mm1/sensor/scan", {"stamp": 0.1}),  # unconvertible: counted, the msgpack message kept
             ("mobman/other/sensor/scan", {"stamp": 0.1}),  # another robot: not converted
             ("mobman/mm1/health/x", {"stamp": 0.1})]  # not a converted key
    for i, (key, msg) in enumerate(msgs):
        data = msgpack.packb(msg)
        writer.write(key, data, 1_000 + i, 2_000 + i)
        tap(key, data, 1_000 + i, 2_000 + i)
    writer.close()
    assert tap.stats.errors == 1 and "sensor/scan" in tap.stats.last_errors[0]
    contents = read_recording(path)
    assert contents.complete and [m.key for m in contents.messages] == [k for k, _ in msgs]  # msgpack only, all of them
    topics: dict[str, int] = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if channel.message_encoding == "protobuf":
                name = schema.name.split(".")[-1]
                getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name).FromString(message.data)
            elif channel.message_encoding == "json":
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
    assert topics["/scan"] == 1 and topics["/tf"] == 5 and topics["/weights/top"] == 1 and topics["/world"] >= 1
    assert {m.message_encoding for m in iter_messages(path, encodings=None)} == {"msgpack", "protobuf", "json"}


def test_the_layout_in_docs_is_the_built_one_and_names_only_real_topics():
    from shared.foxglove_layout import layout_json

    text = (Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json").read_text()
    assert text == layout_json(), "regenerate: python -m shared.foxglove_layout > docs/foxglove-layout.json"
    named: set[str] = set()

    def walk(node) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("topics", "annotations") and isinstance(v, dict):
                    named.update(v)
                elif k in ("imageTopic", "calibrationTopic", "topicPath", "value") and isinstance(v, str):
                    named.add(v.split(".")[0])
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(json.loads(text))
    assert named and named <= set(fc.TOPICS), named - set(fc.TOPICS)
    assert {"/weights/top", "/camera/image", "/mission", "/world", "/robot", "/scan"} <= named


# --- the viewer's --max-rate (a token bucket per key) ----------------------------------------


def test_rate_limiter_bounds_the_mean_rate_and_passes_a_slower_stream_whole():
    from shared.commands.view import RateLimiter

    fast = RateLimiter(30.0)
    taken = sum(fast.take("sensor/scan", i / 100.0) for i in range(1000))  # 100 Hz for 10 s
    assert taken == pytest.approx(30 * 10 + 10, abs=2)  # 30 Hz plus the initial burst of 10
    slow = RateLimiter(30.0)
    bursty = [k * 0.05 + (0.0 if k % 2 else 0.04) for k in range(400)]  # 20 Hz on average, in pairs 10 ms apart
    assert all(slow.take("coord/weights", t) for t in sorted(bursty))
    assert all(RateLimiter(0.0).take("k", 0.0) for _ in range(100))  # 0: no limit
    keys = RateLimiter(1.0, burst=1.0)
    assert keys.take("a", 0.0) and keys.take("b", 0.0) and not keys.take("a", 0.1)  # one bucket per key
