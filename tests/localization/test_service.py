"""The service's step without a network: settings, messages in, state/pose and telemetry out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.localization.exceptions import LocalizationSettingsError
from services.localization.service import Localization
from shared import codec, messages
from shared.exceptions import MobmanError
from shared.runtime import StepContext, configure
from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario
from sim import sensors
from sim.world import Commands, World

SC = load_scenario(DEFAULT_SCENARIO)


def make_service(*argv: str) -> Localization:
    return configure(Localization, list(argv), env={})


def context(tick, odom=None, scan=None, fresh=("sensor/odom", "sensor/scan")) -> StepContext:
    inputs = {"sensor/odom": odom, "sensor/scan": scan}
    fresh_keys = frozenset(k for k in fresh if inputs[k] is not None)
    return StepContext(tick, tick * 0.05, 0.05, "lockstep", inputs, fresh_keys, frozenset(), np.random.default_rng(0))


def stamped(key, msg, tick, seq):
    """A message as the runtime hands it over: header added and validated against the schema."""
    return messages.validate(key, codec.decode(codec.encode({**msg, "stamp": tick * 0.05, "seq": seq, "tick": tick})))


def test_settings():
    svc = make_service()
    np.testing.assert_allclose(svc.state.mean, SC.robot.start)
    np.testing.assert_allclose(np.sqrt(np.diag(svc.state.cov)), [0.2, 0.2, math.radians(5)])
    svc = make_service("--initial-pose", "2,1,0.5", "--initial-std", "0.1,0.1,2")
    np.testing.assert_allclose(svc.state.mean, [2, 1, 0.5])
    for bad in (["--initial-pose", "1,2"], ["--initial-pose", "a,b,c"], ["--initial-std", "0.1,0,1"],
                ["--lost-after-scans", "0"]):
        with pytest.raises(LocalizationSettingsError):
            make_service(*bad)


def test_bad_scenario_refused_with_a_named_error(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nseed = "not a number"\n')
    with pytest.raises(ScenarioError) as info:  # the one error of a bad scenario, from every process
        make_service("--scenario", str(path))
    assert isinstance(info.value, MobmanError)  # main_for exits 2 on it
    assert str(path) in str(info.value)  # says which file


def test_steps_on_simulator_messages_and_publishes_pose_and_telemetry():
    svc = make_service("--initial-std", "0.05,0.05,2")
    world = World.from_scenario(SC, np.random.default_rng(1))
    laser_rng = np.random.default_rng(2)
    laser = sensors.LaserConfig()
    out = {}
    for tick in range(40):
        odom = stamped("sensor/odom", sensors.odom_message(world), tick, tick)
        scan = stamped("sensor/scan", sensors.scan_message(world, laser, laser_rng), tick, tick)
        out = svc.step(context(tick, odom, scan))
        world.step(Commands(wheels=(0.3, 0.35), qd=np.zeros(7), close=False), 0.05)
    pose = stamped("state/pose", out["state/pose"], 39, 0)
    p = world.platform
    # the pose of tick 39 is compared with the world before its last step
    assert pose["tracking"] is True and pose["lines_matched"] >= 2
    assert pose["cov"].shape == (3, 3)
    lines = out["telemetry/localization/lines"]["lines"]
    assert len(lines) == len(SC.walls)
    assert {ln["result"] for ln in lines} <= {"ok", "few_wide", "few_narrow", "short", "gated"}
    ok = [ln for ln in lines if ln["result"] == "ok"]
    assert ok and all(len(ln["innovation"]) == 2 and ln["wide_gate_m"] > 0 for ln in ok)
    filt = out["telemetry/localization/filter"]
    assert filt["odom_status"] == "ok" and filt["std_x"] < 0.05
    assert svc.health_extra()["tracking"] is True
    assert math.hypot(pose["x"] - p.x, pose["y"] - p.y) < 0.1  # moved one tick since: ~2 cm


def test_missing_inputs_predict_only_and_a_repeated_scan_is_not_used_twice():
    svc = make_service()
    out = svc.step(context(0))
    assert out["state/pose"]["lines_matched"] == 0
    np.testing.assert_allclose([out["state/pose"][k] for k in ("x", "y", "theta")], SC.robot.start)
    assert svc.dropped["odom_missing"] == 1
    world = World.from_scenario(SC, np.random.default_rng(1))
    scan = stamped("sensor/scan", sensors.scan_message(world, sensors.LaserConfig(), np.random.default_rng(3)), 1, 7)
    odom = stamped("sensor/odom", sensors.odom_message(world), 1, 1)
    assert svc.step(context(1, odom, scan))["state/pose"]["lines_matched"] >= 2
    assert svc.step(context(2, odom, scan))["state/pose"]["lines_matched"] == 0  # same seq: not reused


def test_clock_restart_reinitialises_the_filter():
    svc = make_service()
    svc.state.mean = np.array([5.0, 5.0, 1.0])
    svc.step(context(10))
    svc.step(context(0))
    np.testing.assert_allclose(svc.state.mean, SC.robot.start)
    assert svc.dropped["clock_restart"] == 1


def test_scenario_without_walls_is_refused(tmp_path):
    from services.localization.exceptions import MapError

    path = tmp_path / "open_field.toml"
    path.write_text('name = "open"\nseed = 1\nmax_time = 10.0\nrate = 20.0\n[robot]\nstart = [0.0, 0.0, 0.0]\n')
    load_scenario(path)  # a valid scenario ...
    with pytest.raises(MapError):  # ... but nothing to localize against
        make_service("--scenario", str(path))


def test_dead_reckoning_telemetry_and_laser_updates_off():
    on, off = make_service(), make_service("--laser-updates", "off")
    with pytest.raises(LocalizationSettingsError):
        make_service("--laser-updates", "maybe")
    world = World.from_scenario(SC, np.random.default_rng(1))
    laser, rng = sensors.LaserConfig(), np.random.default_rng(2)
    for tick in range(30):
        odom = stamped("sensor/odom", sensors.odom_message(world), tick, tick)
        scan = stamped("sensor/scan", sensors.scan_message(world, laser, rng), tick, tick)
        out_on, out_off = on.step(context(tick, odom, scan)), off.step(context(tick, odom, scan))
        world.step(Commands(wheels=(0.3, 0.4), qd=np.zeros(7), close=False), 0.05)
    assert out_on["state/pose"]["lines_matched"] >= 2 and out_off["state/pose"]["lines_matched"] == 0
    # with the laser off, state/pose is exactly the dead reckoning the other one reports on telemetry
    for k in ("x", "y", "theta"):
        assert out_off["state/pose"][k] == pytest.approx(out_on["telemetry/localization/odometry"][k])
    assert out_on["state/pose"]["x"] != pytest.approx(out_off["state/pose"]["x"], abs=1e-6)
