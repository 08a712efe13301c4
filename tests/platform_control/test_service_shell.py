"""The service shell without a network: settings validation and the step wiring."""

import argparse
import math

import numpy as np
import pytest

from services.platform_control.service import PlatformControl
from shared.bus import BusSettings
from shared.exceptions import SettingsError
from shared.runtime import Settings, StepContext
from shared.scenario import DEFAULT_SCENARIO, load_scenario

KEYS = ("state/pose", "sensor/scan", "coord/plan", "coord/weights")


def settings(scenario=None, **args):
    ns = argparse.Namespace(max_age=None, sector_deg=5.0, route="off" if scenario is None else "on")
    for k, v in args.items():
        setattr(ns, k, v)
    return Settings(name="platform_control", bus=BusSettings(robot="t"), args=ns, scenario=scenario)


def ctx(inputs, fresh, tick=0):
    return StepContext(tick, tick * 0.05, 0.05, "lockstep", inputs, frozenset(fresh), frozenset(), np.random.default_rng(0))


def good_inputs():
    return {
        "state/pose": {"x": 0.0, "y": 0.0, "theta": 0.0},
        "sensor/scan": {"ranges": np.full(181, 8.0), "angle_min": -math.pi / 2, "angle_increment": math.pi / 180,
                        "range_max": 8.0},
        "coord/plan": {"phase": "move", "platform_target": np.array([5.0, 0.0]), "visual_servo": False},
        "coord/weights": {"w_mobile": 1.0},
    }


@pytest.mark.parametrize("bad", [{"max_age": 0.0}, {"max_age": -1.0}, {"sector_deg": 0.0}, {"sector_deg": 90.0}])
def test_bad_settings_are_refused(bad):
    with pytest.raises(SettingsError):
        PlatformControl(settings(**bad))


def test_max_age_reaches_the_inputs():
    svc = PlatformControl(settings(max_age=0.4))
    assert set(svc.inputs) == set(KEYS) and all(i.max_age == 0.4 for i in svc.inputs.values())


def test_step_publishes_wheels_and_telemetry_and_counts_modes():
    svc = PlatformControl(settings())
    out = svc.step(ctx({k: None for k in KEYS}, ()))
    assert out["cmd/wheels"] == {"u_left": 0.0, "u_right": 0.0}
    for tick in range(1, 40):
        out = svc.step(ctx(good_inputs(), KEYS, tick))
    assert out["cmd/wheels"]["u_left"] > 0.0 and out["telemetry/platform_control/state"]["mode"] == "run"
    assert svc.health_extra()["modes"] == {"stale": 1, "run": 39}
    stop = svc.safe_outputs(ctx(good_inputs(), KEYS, 40))["cmd/wheels"]
    assert 0.0 < stop["u_left"] < out["cmd/wheels"]["u_left"]  # one ramp step down, not a cut


def test_the_route_layer_needs_a_map():
    with pytest.raises(SettingsError):
        PlatformControl(settings(route="on"))


def test_with_the_route_layer_the_step_publishes_the_route():
    svc = PlatformControl(settings(scenario=load_scenario(DEFAULT_SCENARIO)))
    inputs = good_inputs()
    inputs["state/pose"] = {"x": 1.0, "y": 3.0, "theta": 0.0}
    inputs["coord/plan"]["platform_target"] = np.array([6.2, 1.5])  # beyond the table: not straight
    out = svc.step(ctx(inputs, KEYS, 1))
    route = out["plan/route"]
    assert route["status"] == "following" and route["target"] == [6.2, 1.5]
    wp = np.asarray(route["waypoints"]).reshape(-1, 2)
    assert len(wp) >= 3 and np.allclose(wp[0], [1.0, 3.0]) and np.allclose(wp[-1], [6.2, 1.5])
    assert svc.health_extra()["route_status"] == "following"
