"""The perception service: its step without a network, and its wiring over real Zenoh."""

from __future__ import annotations

import time

import numpy as np
import pytest

from services.perception.ibvs import desired_features
from shared.marker_geometry import marker_centre, pregrasp_tool_pose
from services.perception.service import Perception
from shared import codec, messages
from shared.robot import camera_in_tool, camera_matrix
from shared.runtime import StepContext, configure
from shared.scenario import ScenarioError
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from shared.exceptions import SettingsError
from sim.camera import render_camera
from tests.conftest import wait_until

SCENARIO = load_scenario(DEFAULT_SCENARIO)
BOTTLE = SCENARIO.objects[0]
TWO_TASKS = DEFAULT_SCENARIO.parent / "two-tasks.toml"


def camera_msg(T_tool, tick=0, scenario=SCENARIO, seed=0) -> dict:
    """A sensor/camera message as the simulator sends it, decoded and validated as a service sees it."""
    image = render_camera(scenario, {}, T_tool @ camera_in_tool(), np.random.default_rng(seed))
    msg = {"width": image.shape[1], "height": image.shape[0], "encoding": "bgr8", "data": image.tobytes(),
           "K": camera_matrix(), "stamp": tick * 0.05, "seq": tick, "tick": tick}
    return msg


def validated(msg: dict) -> dict:
    return messages.validate("sensor/camera", codec.decode(codec.encode(msg)))


def service(*argv: str) -> Perception:
    return configure(Perception, list(argv), env={})


def ctx(camera: dict | None, plan: dict | None = None, fresh: bool = True) -> StepContext:
    keys = {"sensor/camera"} if fresh and camera is not None else set()
    return StepContext(0, 0.0, 0.05, "lockstep", {"sensor/camera": camera, "coord/plan": plan}, frozenset(keys),
                       frozenset(), np.random.default_rng(0))


def offset_pose(dx_tool=(0.0, 0.0, 0.0), obj=BOTTLE):
    goal = pregrasp_tool_pose(marker_centre(obj.position, obj.height), 0.0)
    T = goal.copy()
    T[:3, 3] += goal[:3, :3] @ np.asarray(dx_tool)
    return T


def test_step_reports_marker_and_twist_towards_the_pregrasp():
    svc = service()
    # Tool 3 cm along its +x (down) and 6 cm back: the marker appears above centre (u < u*) and small.
    out = svc.step(ctx(validated(camera_msg(offset_pose((0.03, 0.0, -0.06))))))
    marker = out["perception/marker"]
    messages.validate("perception/marker", codec.decode(codec.encode(dict(marker, stamp=0.0, seq=0, tick=0))))
    assert marker["visible"] and not marker["aligned"] and marker["object"] == "bottle"
    assert marker["u"] < marker["desired_u"] - 20
    twist = marker["twist"]
    assert twist[0] < 0 and twist[2] > 0 and abs(twist[1]) < 0.2 * abs(twist[0])
    tele = out["telemetry/perception/servo"]
    assert tele["error_u_px"] < -20 and tele["depth_error_m"] > 0.03
    assert marker["desired_area"] == pytest.approx(desired_features(BOTTLE.radius).area)


def test_step_at_the_pregrasp_is_aligned_with_near_zero_twist():
    out = service().step(ctx(validated(camera_msg(offset_pose()))))
    marker = out["perception/marker"]
    assert marker["visible"] and marker["aligned"]
    assert np.linalg.norm(marker["twist"]) < 0.002


def test_stale_or_missing_camera_gives_not_visible_and_zero_twist():
    svc = service()
    stale = svc.step(ctx(validated(camera_msg(offset_pose((0.03, 0.0, -0.06)))), fresh=False))["perception/marker"]
    missing = svc.step(ctx(None))["perception/marker"]
    for marker in (stale, missing):
        assert marker["visible"] is False and (marker["u"], marker["v"], marker["area"]) == (0.0, 0.0, 0.0)
        assert np.array_equal(marker["twist"], np.zeros(3))
    assert svc.counts["camera_stale"] == 2


def test_plan_task_selects_the_object_and_its_desired_area(tmp_path):
    svc = service("--scenario", str(TWO_TASKS))
    two = load_scenario(TWO_TASKS)
    can = two.object(two.tasks[1].pick)
    msg = validated(camera_msg(offset_pose(obj=can), scenario=two))
    first = svc.step(ctx(msg, plan=None))["perception/marker"]
    second = svc.step(ctx(msg, plan={"task": 1}))["perception/marker"]
    assert first["object"] == two.tasks[0].pick and second["object"] == can.name
    assert second["desired_area"] == pytest.approx(desired_features(can.radius).area)
    assert first["desired_area"] != pytest.approx(second["desired_area"])


@pytest.mark.parametrize("argv", [("--gain-lateral", "0"), ("--max-speed", "-1"), ("--scenario", "/nonexistent.toml")])
def test_bad_settings_are_refused(argv):
    with pytest.raises((SettingsError, ScenarioError)):  # both are MobmanErrors: main_for exits 2
        service(*argv)


# --- over real Zenoh ---------------------------------------------------------------


@pytest.fixture
def alive(bus):
    state = {}
    bus.watch_liveliness("alive/*", lambda suffix, up: state.__setitem__(suffix.split("/", 1)[1], up))
    return state


@pytest.mark.integration
def test_lockstep_service_answers_each_tick_and_drops_bad_frames(bus, launch, collector, alive):
    proc = launch("services.perception", "--time-mode", "lockstep", "--lockstep-timeout", "2.0")
    wait_until(lambda: alive.get("perception") is True, 20, what="alive/perception")
    bus.subscribe("perception/marker", collector)
    health = {}
    bus.subscribe("health/perception", lambda k, m: health.update(m))
    frames = {0: camera_msg(offset_pose((0.03, 0.0, -0.06)), 0), 1: camera_msg(offset_pose(), 1)}
    for tick, msg in frames.items():
        bus.publish("clock", {"tick": tick, "stamp": tick * 0.05, "dt": 0.05, "mode": "lockstep"}, stamp=tick * 0.05, tick=tick)
        # A camera frame with the wrong byte count is dropped before the step, and counted.
        bus.publish_bytes("sensor/camera", codec.encode(dict(msg, data=msg["data"][:-3])))
        bus.publish("sensor/camera", {k: v for k, v in msg.items() if k not in ("seq",)})
        wait_until(lambda: any(m["tick"] == tick for m in collector.messages()), 20, what=f"perception/marker tick {tick}")
    by_tick = {m["tick"]: m for m in collector.messages()}
    assert by_tick[0]["visible"] and by_tick[0]["twist"][2] > 0 and not by_tick[0]["aligned"]
    assert by_tick[1]["visible"] and by_tick[1]["aligned"]
    wait_until(lambda: health.get("drops", {}).get("wrong_shape", 0) >= 2, 10, what="dropped frames counted")
    assert proc.proc.poll() is None


@pytest.mark.integration
def test_realtime_service_stops_the_twist_when_frames_stop(bus, launch, collector, alive):
    launch("services.perception", "--time-mode", "realtime", "--rate", "20")
    wait_until(lambda: alive.get("perception") is True, 20, what="alive/perception")
    bus.subscribe("perception/marker", collector)
    msg = camera_msg(offset_pose((0.0, 0.03, -0.05)))
    for _ in range(10):
        bus.publish("sensor/camera", {k: v for k, v in msg.items() if k not in ("seq", "tick")})
        time.sleep(0.05)
    wait_until(lambda: any(m["visible"] for m in collector.messages()), 10, what="a visible marker")
    seen = [m for m in collector.messages() if m["visible"]][-1]
    assert seen["twist"][1] < 0  # tool 3 cm along +y: servo back along -y
    # No more frames: within the input age limit (3 periods) the marker is reported lost.
    n = len(collector.messages())
    wait_until(lambda: len(collector.messages()) > n + 10, 10, what="more marker messages")
    last = collector.last()
    assert last["visible"] is False and np.array_equal(last["twist"], np.zeros(3))


@pytest.mark.parametrize("K", [np.zeros((3, 3)), np.diag([280.0, 280.0, 0.0]), np.diag([-280.0, 280.0, 1.0])])
def test_degenerate_intrinsics_drop_the_frame_and_count_it(K):
    svc = service()
    msg = validated(camera_msg(offset_pose((0.03, 0.0, -0.06))))
    msg["K"] = K
    marker = svc.step(ctx(msg))["perception/marker"]
    assert marker["visible"] is False and np.array_equal(marker["twist"], np.zeros(3))
    assert svc.counts["bad_image"] == 1
