"""``mobman bench`` stage: one platform-control tick (scan to wheels), alone (no floor of its own).

Run: python -m services.platform_control.bench [--quick]. The scan is the simulator's at the
default scenario's start, 181 beams; the target is in front of the table, as in
tests/bench/bench_platform_control.py.
"""

from __future__ import annotations

import numpy as np

from services.platform_control.step import ControlSettings, TickInputs, control_step, initial_state
from shared.benchmark import Row, row, stage_main, time_calls
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import sensors
from sim.world import World


def run(quick: bool) -> list[Row]:
    world = World.from_scenario(load_scenario(DEFAULT_SCENARIO), np.random.default_rng(0))
    scan = sensors.scan_message(world, sensors.LaserConfig(), np.random.default_rng(1))
    p = world.platform
    inputs = TickInputs({"x": p.x, "y": p.y, "theta": p.theta}, scan,
                        {"platform_target": np.array([3.2, 3.0]), "stop": False}, {"w_mobile": 1.0})
    settings, rng = ControlSettings(), np.random.default_rng(2)
    state = [initial_state()]

    def tick(_k: int) -> None:
        state[0] = control_step(state[0], inputs, 0.05, settings, rng).state

    return [row("platform tick", time_calls(tick, 500 if quick else 3000, warmup=50),
                note="scan obstacles, Eq. 8-21, limits, wheels; 181 beams")]


if __name__ == "__main__":
    raise SystemExit(stage_main(run))
