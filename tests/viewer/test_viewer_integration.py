"""The Foxglove view and Foxglove-decodable recordings of a real (short, lockstep) run.

One `mobman run --view` of the paper scenario cut to a few simulated seconds serves
every test of this module: a Foxglove WebSocket client written here joins the view while
the run goes, an independent Zenoh subscriber counts what the run published, and
`mobman record` records the whole run (camera included). The recording is then opened
with independent readers: the `mcap` package's reader, Foxglove's own protobuf classes
(`foxglove-schemas-protobuf`) for the built-in schemas and `jsonschema` for the JSON ones.
"""

from __future__ import annotations

import importlib
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import cv2
import jsonschema
import msgpack
import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader

from shared import foxglove_convert as fc
from shared import robot as robot_model
from shared.bus import Bus, BusSettings
from shared.commands.view import DEFAULT_MAX_RATE_HZ
from shared.recording import iter_messages
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from tests.conftest import ROOT, Process, free_port, wait_port, wait_until
from tests.monitoring.test_record_replay_integration import cli_env
from tests.viewer.foxglove_ws import watch

# The module's one run took 85 s (load 14) to 300 s (load 30) of wall time here, and more than the
# suite's 300 s default at load 45 (the run's start-up alone can take minutes), hence 900 s.
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]

SIM_SECONDS = 20.0  # the run's max_time: longer than the client's watch even when lockstep runs fast
WATCH_S = 6.0  # how long the WebSocket client stays subscribed


def _short_scenario(tmp: Path) -> Path:
    text = DEFAULT_SCENARIO.read_text()
    assert "max_time = 180.0" in text
    path = tmp / "short.toml"
    path.write_text(text.replace("max_time = 180.0", f"max_time = {SIM_SECONDS}"))
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The run, the WebSocket client's view of it, what Zenoh carried meanwhile, and its recording."""
    tmp = tmp_path_factory.mktemp("viewer")
    scenario_path = _short_scenario(tmp)
    port, view_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    robot = "v" + str(port)
    env = cli_env()
    run = Process([sys.executable, "-m", "shared.cli", "run", "--scenario", str(scenario_path), "--listen", endpoint,
                   "--robot", robot, "--out", str(tmp / "out"), "--view", "--view-port", str(view_port), "--max-wall", "400"],
                  env, tmp / "run.log")
    rec = None
    try:
        wait_port(port, 60)
        mcap_path = tmp / "run.mcap"
        rec = Process([sys.executable, "-m", "shared.cli", "record", "-o", str(mcap_path), f"mobman/{robot}/**", "--connect",
                       endpoint, "--scenario", str(scenario_path)], env, tmp / "record.log")
        seen: dict[str, list[tuple[float, int]]] = {"sensor/scan": [], "coord/weights": []}
        lock = threading.Lock()
        with Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="test") as bus:
            def counter(key: str):
                def on_message(_key, msg) -> None:
                    with lock:
                        seen[key].append((time.monotonic(), msg["tick"]))
                return on_message

            for key in seen:
                bus.subscribe(key, counter(key))
            wait_until(lambda: len(seen["coord/weights"]) > 3, 300, 0.1, what="the run's first ticks")
            wait_port(view_port, 30)
            # The client offers only the protocol's old name, foxglove.websocket.v1 (what older
            # viewers send); a second one, at the same time, only the new name foxglove.sdk.v1.
            new_name: dict = {}
            other = threading.Thread(target=lambda: new_name.update(got=watch(
                view_port, ("/mission", "/camera/image"), 3.0, wait_channels=fc.TOPICS, timeout=120,
                subprotocols=("foxglove.sdk.v1",))))
            other.start()
            client = watch(view_port, ("/scan", "/weights/top", "/tf"), WATCH_S, wait_channels=fc.TOPICS, timeout=120,
                           subprotocols=("foxglove.websocket.v1",))
            other.join(150)
            with lock:
                zenoh_seen = {k: list(v) for k, v in seen.items()}
        assert run.proc.wait(400) in (0, 1), run.output()  # 1: the cut mission "fails" at max_time
        rec.proc.send_signal(signal.SIGINT)
        assert rec.proc.wait(60) == 0, rec.output()
        yield {"client": client, "new_name_client": new_name.get("got"), "zenoh": zenoh_seen, "mcap": mcap_path, "scenario": load_scenario(scenario_path),
               "robot": robot, "run_log": run.output(), "record_log": rec.output(), "out": tmp / "out"}
    finally:
        if rec is not None:
            rec.stop()
        run.stop(20)


# --- the live view --------------------------------------------------------------------------


def test_client_gets_server_info_and_every_channel(run):
    c = run["client"]
    assert c.subprotocol == "foxglove.websocket.v1"  # the old name, through mobman view's relay
    n = run["new_name_client"]
    assert n is not None and n.subprotocol == "foxglove.sdk.v1" and set(fc.TOPICS) <= set(n.channels)
    # the viewer takes sensor/camera from Zenoh only while a client watches the image: this one does
    assert len(n.messages.get("/camera/image", [])) >= 2, {t: len(m) for t, m in n.messages.items()}
    assert c.server_info is not None and c.server_info["name"] == f"mobman {run['robot']}"
    assert set(fc.TOPICS) <= set(c.channels), sorted(c.channels)
    for topic, cls in fc.PROTOBUF_CHANNELS.items():
        ch = c.channels[topic]
        assert ch["encoding"] == "protobuf" and ch["schemaName"] == cls.get_schema().name, ch
    for topic in fc.JSON_CHANNELS:
        assert c.channels[topic]["encoding"] == "json" and json.loads(c.channels[topic]["schema"])["title"]


def _ticks_in_window(seen: list[tuple[float, int]], t0: float, t1: float) -> list[int]:
    return [k for t, k in seen if t0 <= t <= t1]


def test_client_receives_scan_and_weights_at_the_run_rate(run):
    c = run["client"]
    scan_pb = importlib.import_module("foxglove_schemas_protobuf.LaserScan_pb2").LaserScan
    rate = run["scenario"].rate
    scans = [scan_pb.FromString(p) for _, _, p in c.messages["/scan"]]
    weights = [json.loads(p) for _, _, p in c.messages["/weights/top"]]
    assert len(scans) > 5 and len(weights) > 5
    assert all(len(s.ranges) == 181 for s in scans)
    scan_ticks = [round((s.timestamp.seconds + s.timestamp.nanos * 1e-9) * rate) for s in scans]
    weight_ticks = [w["tick"] for w in weights]
    # The run's rate as an independent Zenoh subscriber saw it in the same window; the viewer takes
    # every tick up to its --max-rate (30 Hz) and thins a faster lockstep run to that rate.
    for topic, key, ticks in (("/scan", "sensor/scan", scan_ticks), ("/weights/top", "coord/weights", weight_ticks)):
        arrivals = [a for a, _, _ in c.messages[topic]]
        zt = _ticks_in_window(run["zenoh"][key], arrivals[0], arrivals[-1])
        zenoh_rate = (len(zt) - 1) / (arrivals[-1] - arrivals[0])
        print(f"{topic}: client {c.rate(topic):.2f} Hz, zenoh {key} {zenoh_rate:.2f} Hz, {len(arrivals)} messages")
        assert c.rate(topic) == pytest.approx(min(zenoh_rate, DEFAULT_MAX_RATE_HZ), rel=0.2, abs=0.5)
        assert ticks == sorted(set(ticks)), ticks  # in order, none twice
        if zenoh_rate < 0.7 * DEFAULT_MAX_RATE_HZ:  # well below the limit: every tick of the window came through
            assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), ticks
    tf_pb = importlib.import_module("foxglove_schemas_protobuf.FrameTransforms_pb2").FrameTransforms
    tfs = [tf_pb.FromString(p) for _, _, p in c.messages["/tf"]]
    assert tfs and {t.child_frame_id for t in tfs[-1].transforms} >= {"base", "arm_base", "tool", *fc.LINK_FRAMES}


# --- the recording ----------------------------------------------------------------------------


def _pb_class(schema_name: str):
    name = schema_name.split(".")[-1]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


@pytest.fixture(scope="module")
def decoded(run):
    """Every Foxglove message of the recording, decoded by independent readers: topic -> [(log ns, message)]."""
    out: dict[str, list] = {}
    raw: dict[str, list] = {}
    with open(run["mcap"], "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "msgpack":
                assert channel.schema_id == 0
                raw.setdefault(channel.topic, []).append(msgpack.unpackb(message.data))
                continue
            assert schema is not None, channel.topic
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)  # the schema travels in the file
                assert any(f"{fd.package}.{m.name}" == schema.name for fd in fds.file for m in fd.message_type)
                msg = _pb_class(schema.name).FromString(message.data)
            else:
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                msg = json.loads(message.data)
                jsonschema.validate(msg, json.loads(schema.data))
            out.setdefault(channel.topic, []).append((message.log_time, msg))
    return {"fox": out, "raw": raw}


def test_recording_has_every_foxglove_channel(decoded):
    missing = set(fc.TOPICS) - set(decoded["fox"])
    assert not missing, sorted(decoded["fox"])
    routes = [m for _, m in decoded["fox"]["/plan/route"] if m.entities]  # the route layer's route, drawn on the floor
    assert routes and len(routes[-1].entities[0].lines[0].points) >= 2


def test_recorded_scan_image_and_poses_are_sane(run, decoded):
    fox = decoded["fox"]
    scans = [m for _, m in fox["/scan"]]
    assert scans and all(len(s.ranges) == 181 for s in scans)
    assert all(0.0 < r <= robot_model.LASER_RANGE_MAX + 1e-6 for s in scans for r in s.ranges)
    assert scans[-1].end_angle - scans[-1].start_angle == pytest.approx(math.pi, abs=1e-6) and scans[-1].frame_id == "laser"
    images = [m for _, m in fox["/camera/image"]]
    assert images and images[-1].format == "jpeg"
    img = cv2.imdecode(np.frombuffer(images[-1].data, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (robot_model.CAMERA_HEIGHT, robot_model.CAMERA_WIDTH, 3)
    cal = fox["/camera/calibration"][-1][1]
    assert (cal.width, cal.height, cal.K[0]) == (robot_model.CAMERA_WIDTH, robot_model.CAMERA_HEIGHT, robot_model.CAMERA_FOCAL_PX)
    ann = fox["/camera/annotations"][-1][1]
    assert ann.texts  # "no marker" or the marker's label
    # The estimate beside the truth: both poses in the world, within a few cm of each other.
    est, true = fox["/pose/estimated"][-1][1], fox["/pose/true"][-1][1]
    assert est.frame_id == true.frame_id == "world"
    assert math.hypot(est.pose.position.x - true.pose.position.x, est.pose.position.y - true.pose.position.y) < 0.1
    ellipse = fox["/pose/covariance"][-1][1].entities[0].cylinders[0]
    assert 0.0 < ellipse.size.y <= ellipse.size.x < 1.0
    for _, w in fox["/weights/top"]:
        assert set(w["w"]) == {"mobile", "acquisition", "retract"} and set(w["alpha"]) == {"mobile", "acquisition", "retract"}
        assert all(-1.0 <= v <= 1.0 for v in w["w"].values())
    assert fox["/weights/platform"] and fox["/weights/tool"] and fox["/mission"][-1][1]["phase"]


def _matrix(t) -> np.ndarray:
    x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
    return T


def test_transforms_chain_from_world_to_the_tool(run, decoded):
    """world → base → arm_base → lwr_link1..7 → tool composes to the simulator's true tool pose of the same tick."""
    truth = {round(m["stamp"], 6): m for m in decoded["raw"][f"mobman/{run['robot']}/truth/state"]}
    checked = 0
    for _, tfs in decoded["fox"]["/tf"]:
        by_child = {t.child_frame_id: t for t in tfs.transforms}
        stamp = round(tfs.transforms[0].timestamp.seconds + tfs.transforms[0].timestamp.nanos * 1e-9, 6)
        if stamp not in truth:
            continue
        T, frame = np.eye(4), "tool"
        while frame != "world":
            t = by_child[frame]  # a missing link raises: the chain must be whole
            T = _matrix(t) @ T
            frame = t.parent_frame_id
        np.testing.assert_allclose(T, np.asarray(truth[stamp]["tool_pose"]).reshape(4, 4), atol=1e-6)
        checked += 1
    assert checked > 10


def test_scene_holds_every_obstacle_wall_object_and_place(run, decoded):
    sc = run["scenario"]
    world = decoded["fox"]["/world"][-1][1]
    ids = {e.id for e in world.entities}
    assert ids >= {f"obstacle/{i}" for i in range(len(sc.obstacles))} | {f"wall/{i}" for i in range(len(sc.walls))} \
        | {f"place/{i}" for i in range(len(sc.tasks))}
    for i, ob in enumerate(sc.obstacles):
        e = next(e for e in world.entities if e.id == f"obstacle/{i}")
        prim = (e.cylinders or e.cubes)[0]
        assert prim.size.z == pytest.approx(ob.height)  # drawn with its height
        assert (prim.pose.position.x, prim.pose.position.y) == pytest.approx(tuple(ob.center))
    objects = decoded["fox"]["/world/objects"][-1][1]
    assert {e.id for e in objects.entities} >= {f"object/{o.name}" for o in sc.objects}
    robot_scene = decoded["fox"]["/robot"][-1][1]
    assert {e.id for e in robot_scene.entities} == {"robot/platform", "robot/arm", "robot/gripper"}
    assert len(next(e for e in robot_scene.entities if e.id == "robot/arm").cylinders) == 5  # the link capsules


def test_replay_and_plot_read_only_the_msgpack_channels(run, tmp_path):
    keys = {m.key for m in iter_messages(run["mcap"])}
    assert keys and all(k.startswith(f"mobman/{run['robot']}/") for k in keys)
    everything = {m.message_encoding for m in iter_messages(run["mcap"], encodings=None)}
    assert everything == {"msgpack", "protobuf", "json"}
    import subprocess

    plot = subprocess.run([sys.executable, "-m", "shared.cli", "plot", str(run["mcap"]), "-o", str(tmp_path), "--robot", run["robot"]],
                          cwd=ROOT, env=cli_env(), capture_output=True, text=True, timeout=300, check=False)
    assert plot.returncode == 0, plot.stderr
    assert (tmp_path / "weights.png").stat().st_size > 1000
