"""Benchmark of one platform-control tick (control_step): scan -> obstacles -> Eq. 8-21 -> limits -> wheels.

Run: .venv/bin/python tests/bench/bench_platform_control.py
Uses real scans of the bundled paper scenario (181 and 361 beams) from the simulator's ray caster.
Prints median (p50) and p99 in microseconds.
"""

from __future__ import annotations

import time

import numpy as np

from services.platform_control.step import ControlSettings, TickInputs, control_step, initial_state
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import sensors
from sim.world import World


def bench(beams: int, n: int = 5000) -> tuple[float, float, int]:
    world = World.from_scenario(load_scenario(DEFAULT_SCENARIO), np.random.default_rng(0))
    scan = sensors.scan_message(world, sensors.LaserConfig(beams=beams), np.random.default_rng(1))
    p = world.platform
    inputs = TickInputs({"x": p.x, "y": p.y, "theta": p.theta}, scan,
                        {"platform_target": np.array([3.2, 3.0]), "stop": False}, {"w_mobile": 1.0})
    settings = ControlSettings()
    rng = np.random.default_rng(2)
    state = initial_state()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        r = control_step(state, inputs, 0.05, settings, rng)
        times.append(time.perf_counter() - t0)
        state = r.state
    a = np.array(times[50:]) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99)), int(r.telemetry["n_obstacles"])


if __name__ == "__main__":
    for beams in (181, 361):
        p50, p99, n_obs = bench(beams)
        print(f"control_step, {beams} beams ({n_obs} sector obstacles)   p50 {p50:7.1f} us   p99 {p99:7.1f} us")
