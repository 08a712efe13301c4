"""Platform control with the simulator and the real localization, over real Zenoh (lockstep).

Processes: ``python -m sim`` (world, laser, clock), ``python -m services.localization`` (state/pose),
``python -m services.platform_control``. The test plays the coordinator: for every clock tick it
publishes ``coord/plan`` (the platform target) and ``coord/weights`` (w_mobile = 1), plus zero
``cmd/arm`` and ``cmd/gripper`` so the simulator does not wait for them.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from shared import robot
from tests.conftest import wait_until
from tests.platform_control.closed_loop import TARGET

pytestmark = pytest.mark.integration

SCENARIOS = Path(__file__).with_name("scenarios")
DT = 0.05
D_S = 0.25


class Log:
    """What the bus delivers, by tick; callbacks only store."""

    def __init__(self):
        self.lock = threading.Lock()
        self.clock_tick = -1
        self.truth: dict[int, dict] = {}
        self.wheels: dict[int, dict] = {}
        self.telemetry: dict[int, dict] = {}
        self.alive: set[str] = set()

    def on_clock(self, _k, m):
        with self.lock:
            self.clock_tick = max(self.clock_tick, m["tick"])

    def on_truth(self, _k, m):
        with self.lock:
            self.truth[m["tick"]] = m

    def on_wheels(self, _k, m):
        with self.lock:
            self.wheels[m["tick"]] = m

    def on_telemetry(self, _k, m):
        with self.lock:
            self.telemetry[m["tick"]] = m

    def on_alive(self, suffix, up):
        with self.lock:
            (self.alive.add if up else self.alive.discard)(suffix.split("/", 1)[1])


def start(bus, launch, scenario: str, max_ticks: int, pc_args=(), sim_args=()):
    log = Log()
    bus.subscribe("clock", log.on_clock)
    bus.subscribe("truth/state", log.on_truth)
    bus.subscribe("cmd/wheels", log.on_wheels)
    bus.subscribe("telemetry/platform_control/state", log.on_telemetry)
    bus.watch_liveliness("alive/*", log.on_alive)
    path = str(SCENARIOS / f"{scenario}.toml")
    procs = {
        "localization": launch("services.localization", "--time-mode", "lockstep", "--scenario", path),
        # the paper's layer (Eq. 8-21) alone: these cases measure it (the route layer: test_route_closed_loop.py)
        "platform_control": launch("services.platform_control", "--time-mode", "lockstep", "--route", "off", *pc_args),
    }
    procs["sim"] = launch("sim", "--time-mode", "lockstep", "--scenario", path, "--max-ticks", str(max_ticks),
                          "--camera-every", "0", "--wait-for", "localization,platform_control", *sim_args)
    return log, procs


def play_coordinator(bus, log: Log, procs, max_ticks: int, until=None, target=TARGET, wall_timeout=150.0):
    """Publish plan/weights/arm/gripper for each tick until ``until(log)`` or max_ticks."""
    plan = {"phase": "move", "task": 0, "platform_target": list(target), "tool_target": None, "visual_servo": False}
    weights = {"w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}
    sent = -1
    deadline = time.monotonic() + wall_timeout
    while sent < max_ticks - 1 and time.monotonic() < deadline:
        with log.lock:
            tick = log.clock_tick
        if tick > sent:
            stamp = tick * DT
            bus.publish("coord/plan", plan, stamp=stamp, tick=tick)
            bus.publish("coord/weights", weights, stamp=stamp, tick=tick)
            bus.publish("cmd/arm", {"qd": np.zeros(7)}, stamp=stamp, tick=tick)
            bus.publish("cmd/gripper", {"close": False}, stamp=stamp, tick=tick)
            sent = tick
            if until is not None and until(log):
                return sent
        else:
            time.sleep(0.001)
        for name, p in procs.items():
            assert p.proc.poll() is None, f"{name} exited:\n{p.output()[-3000:]}"
    return sent


def reached(log: Log, target=TARGET, tol=0.2) -> bool:
    with log.lock:
        last = log.truth[max(log.truth)] if log.truth else None
    return last is not None and math.hypot(last["x"] - target[0], last["y"] - target[1]) < tol


def figures(log: Log, target=TARGET, tol=0.2):
    with log.lock:
        ticks = sorted(log.truth)
        truth = [log.truth[t] for t in ticks]
    path = np.array([[m["x"], m["y"]] for m in truth])
    dist = np.hypot(path[:, 0] - target[0], path[:, 1] - target[1])
    hit = np.nonzero(dist < tol)[0]
    t_reach = truth[hit[0]]["t"] if hit.size else math.inf
    clearance = min(m["platform_clearance"] for m in truth if m["platform_clearance"] is not None)
    collided = any(m["collision"] for m in truth)
    return path, t_reach, clearance, collided


def _y_at(path, x):
    return path[int(np.argmin(np.abs(path[:, 0] - x))), 1]


CASES = {
    # name: (max simulated s, check of the path)
    "empty": (20.0, lambda path: np.abs(path[:, 1] - 3.0).max() < 0.1),
    "obstacle": (35.0, lambda path: abs(_y_at(path, 4.5) - 3.0) > 0.7),
    "gap_wide": (30.0, lambda path: 2.25 < _y_at(path, 4.5) < 3.75),
    "gap_narrow": (70.0, lambda path: not (2.5 < _y_at(path, 4.5) < 3.5)),
    "mover": (50.0, lambda path: True),
}


@pytest.mark.parametrize("scenario", list(CASES))
def test_reaches_the_target_without_collision(bus, launch, scenario, record_property):
    max_s, path_ok = CASES[scenario]
    max_ticks = int(max_s / DT)
    log, procs = start(bus, launch, scenario, max_ticks)
    play_coordinator(bus, log, procs, max_ticks, until=reached)
    wait_until(lambda: len(log.truth) > 10, timeout=10, what="truth/state")
    path, t_reach, clearance, collided = figures(log)
    record_property("time_to_target_s", t_reach)
    record_property("min_clearance_m", clearance)
    print(f"\n[{scenario}] time to target {t_reach:.2f} s, min clearance {clearance:.3f} m")
    assert math.isfinite(t_reach), f"target not reached in {max_s} s; last pose {path[-1]}"
    assert not collided
    assert path_ok(path), path[::20]
    if scenario in ("obstacle", "gap_wide"):
        assert clearance > 0.8 * D_S
    with log.lock:
        telemetry = [log.telemetry[t] for t in sorted(log.telemetry)]
    assert any(m.get("mode") == "run" for m in telemetry)
    for key in ("w_tar", "w_obs", "alpha_tar", "alpha_obs", "gamma_tar_obs", "gamma_obs_tar", "rho", "phi",
                "phi_dot", "v"):
        assert key in telemetry[-1]


def test_stops_with_a_ramp_when_the_pose_stops_arriving(bus, launch):
    max_ticks = 400
    log, procs = start(bus, launch, "empty", max_ticks, pc_args=("--lockstep-timeout", "0.15"),
                       sim_args=("--command-timeout", "3.0"))

    def fast(lg):
        with lg.lock:
            return bool(lg.truth) and lg.truth[max(lg.truth)]["v"] > 0.5

    kill_tick = play_coordinator(bus, log, procs, max_ticks, until=fast)
    procs.pop("localization").kill()  # the pose stops arriving

    def stopped(lg):
        with lg.lock:
            recent = [lg.wheels[t] for t in sorted(lg.wheels) if t > kill_tick + 5]
        return len(recent) >= 5 and all(abs(w["u_left"]) + abs(w["u_right"]) == 0.0 for w in recent[-5:])

    play_coordinator(bus, log, procs, max_ticks, until=stopped, wall_timeout=60.0)
    with log.lock:
        wheels = [log.wheels[t] for t in sorted(log.wheels) if t >= kill_tick - 2]
        modes = [log.telemetry[t].get("mode") for t in sorted(log.telemetry) if t > kill_tick + 2]
    v = np.array([0.5 * (w["u_left"] + w["u_right"]) * math.pi * robot.WHEEL_DIAMETER for w in wheels])
    assert v[0] > 0.4 and v[-1] == 0.0
    assert np.all(np.diff(v) >= -robot.A_MAX * DT - 1e-6), np.diff(v)  # ramped: never a jump
    assert "stale" in modes
