"""In-process closed loop: the simulator's World and laser + control_step, no network.

Used by the unit tests (fast, deterministic) and to report clearance/time figures; the
integration tests run the same scenarios through real processes over Zenoh.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from services.platform_control.step import ControlSettings, TickInputs, control_step, initial_state
from shared.scenario import load_scenario
from sim import sensors
from sim.world import Commands, World

SCENARIOS = Path(__file__).with_name("scenarios")
TARGET = (8.5, 3.0)


class Run(NamedTuple):
    reached: bool
    time_to_target: float  # s, or inf
    min_clearance: float  # m, from the simulator's collision model
    collided: bool
    path: np.ndarray  # (T, 3) true x, y, theta
    modes: list


def run_scenario(name: str, target=TARGET, max_time: float | None = None, tol: float = 0.2,
                 settings: ControlSettings | None = None, beams: int = 181) -> Run:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    dt = 1.0 / sc.rate
    world = World.from_scenario(sc, np.random.default_rng(sc.seed))
    laser = sensors.LaserConfig(beams=beams)
    laser_rng = np.random.default_rng(5)
    rng = np.random.default_rng(6)
    settings = settings or ControlSettings()
    state = initial_state()
    plan = {"phase": "move", "task": 0, "platform_target": np.asarray(target, float), "tool_target": None,
            "visual_servo": False}
    weights = {"w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}
    path, modes, collided = [], [], False
    t_reached = math.inf
    for _ in range(int((max_time or sc.max_time) / dt)):
        p = world.platform
        pose = {"x": p.x, "y": p.y, "theta": p.theta}
        scan = sensors.scan_message(world, laser, laser_rng)
        res = control_step(state, TickInputs(pose, scan, plan, weights), dt, settings, rng)
        state = res.state
        modes.append(res.mode)
        world.step(Commands(wheels=(res.wheels["u_left"], res.wheels["u_right"])), dt)
        path.append((world.platform.x, world.platform.y, world.platform.theta))
        collided |= world.collision
        if math.hypot(world.platform.x - target[0], world.platform.y - target[1]) < tol:
            t_reached = world.t
            break
    return Run(math.isfinite(t_reached), t_reached, float(world.min_platform_clearance), collided,
               np.array(path), modes)
