"""The controllers consume state/pose.tracking, over real Zenoh (lockstep, the test is the clock).

platform_control: drives while the pose is trusted, ramps to a stop while it is not, drives again
when it is back. coordinator: its plan says stop ("pose not trusted") while tracking is false, so
no phase advances and no grasp starts; it resumes afterwards. Both count the events on health.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from tests.conftest import wait_until

pytestmark = pytest.mark.integration

DT = 0.05
TRUSTED, UNTRUSTED = range(0, 40), range(40, 80)  # then trusted again from tick 80 to 119
TICKS = 120


class Seen:
    def __init__(self):
        self.lock = threading.Lock()
        self.by_key: dict[str, dict[int, dict]] = {}
        self.health: dict[str, dict] = {}
        self.alive: set[str] = set()

    def on(self, key):
        def cb(_k, m):
            with self.lock:
                self.by_key.setdefault(key, {})[m["tick"]] = m
        return cb

    def on_health(self, key, m):
        with self.lock:
            self.health[key] = m

    def on_alive(self, suffix, up):
        with self.lock:
            (self.alive.add if up else self.alive.discard)(suffix.split("/", 1)[1])

    def has(self, key, tick):
        with self.lock:
            return tick in self.by_key.get(key, {})


def _start(bus, launch, service, keys_seen):
    seen = Seen()
    for key in keys_seen:
        bus.subscribe(key, seen.on(key))
    bus.subscribe(f"health/{service}", lambda _k, m: seen.on_health(service, m))
    bus.watch_liveliness("alive/*", seen.on_alive)
    extra = ("--watch", "") if service == "coordinator" else ()
    launch(f"services.{service}", "--time-mode", "lockstep", "--lockstep-timeout", "20", *extra)
    wait_until(lambda: service in seen.alive, timeout=30, what=f"alive/{service}")
    return seen


def _pose(x: float, tick: int) -> dict:
    return {"x": x, "y": 3.0, "theta": 0.0, "cov": np.eye(3) * 1e-4, "lines_matched": 3,
            "tracking": tick not in UNTRUSTED}


def test_platform_ramps_to_a_stop_while_the_pose_is_not_trusted(bus, launch):
    seen = _start(bus, launch, "platform_control", ("cmd/wheels", "telemetry/platform_control/state"))
    scan = {"ranges": np.full(181, 8.0), "angle_min": -np.pi / 2, "angle_increment": np.pi / 180, "range_max": 8.0}
    plan = {"phase": "move", "task": 0, "platform_target": [6.0, 3.0], "tool_target": None, "visual_servo": False}
    weights = {"w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}
    x = 1.0
    for tick in range(TICKS):
        stamp = tick * DT
        bus.publish("clock", {"tick": tick, "dt": DT, "mode": "lockstep"}, stamp=stamp, tick=tick)
        for key, msg in {"state/pose": _pose(x, tick), "sensor/scan": scan, "coord/plan": plan,
                         "coord/weights": weights}.items():
            bus.publish(key, msg, stamp=stamp, tick=tick)
        wait_until(lambda t=tick: seen.has("cmd/wheels", t), timeout=20, what=f"cmd/wheels of tick {tick}")
        wheels = seen.by_key["cmd/wheels"][tick]
        x += (wheels["u_left"] + wheels["u_right"]) / 2 * np.pi * 0.48 * DT  # the platform moves as commanded
    with seen.lock:
        speed = np.array([(seen.by_key["cmd/wheels"][t]["u_left"] + seen.by_key["cmd/wheels"][t]["u_right"]) / 2
                          for t in range(TICKS)])
        modes = {t: m["mode"] for t, m in seen.by_key["telemetry/platform_control/state"].items()}
    assert speed[39] > 0.2  # driving while trusted
    assert np.all(np.diff(speed[40:80]) <= 1e-9)  # ramping down, never up, while not trusted
    assert abs(speed[79]) < 1e-6  # stopped
    assert speed[119] > 0.2  # and driving again
    assert all(modes[t] == "untracked" for t in UNTRUSTED if t in modes)
    wait_until(lambda: seen.health.get("platform_control", {}).get("untracked_stops", 0) == 1,
               timeout=10, what="one untracked stop counted on health/platform_control")


def test_coordinator_waits_while_the_pose_is_not_trusted_and_resumes(bus, launch):
    seen = _start(bus, launch, "coordinator", ("coord/plan",))
    inputs = {
        "sensor/joints": {"q": np.array([0.0, -0.3, 0.0, 2.0, 0.0, -0.8, 0.0]), "qd": np.zeros(7)},
        "sensor/gripper": {"opening": 0.068, "holding": None},
        "perception/marker": {"visible": False, "u": 0.0, "v": 0.0, "area": 0.0, "twist": np.zeros(3)},
    }
    for tick in range(TICKS):
        stamp = tick * DT
        bus.publish("clock", {"tick": tick, "dt": DT, "mode": "lockstep"}, stamp=stamp, tick=tick)
        for key, msg in {"state/pose": _pose(1.0, tick), **inputs}.items():
            bus.publish(key, msg, stamp=stamp, tick=tick)
        wait_until(lambda t=tick: seen.has("coord/plan", t), timeout=20, what=f"coord/plan of tick {tick}")
    with seen.lock:
        plans = dict(seen.by_key["coord/plan"])
    # stop, with the reason, exactly while untrusted; the mission (its phase) holds and then goes on
    assert all(plans[t]["stop"] and plans[t]["stop_reason"] == "pose not trusted" for t in UNTRUSTED)
    assert not any(plans[t]["stop"] for t in (*range(5, 40), *range(80, TICKS)))
    assert len({plans[t]["phase"] for t in UNTRUSTED}) == 1
    wait_until(lambda: seen.health.get("coordinator", {}).get("untracked_waits", 0) == 1,
               timeout=10, what="one untracked wait counted on health/coordinator")
