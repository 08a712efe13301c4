"""In-process closed loop: the simulator's World and laser + control_step, no network.

Used by the unit tests (fast, deterministic) and to report clearance/time figures; the
integration tests run the same scenarios through real processes over Zenoh.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from services.platform_control.route import RouteFollower, RouteSettings, guided_step
from services.platform_control.step import ControlSettings, TickInputs, initial_state
from shared.scenario import load_scenario
from shared.sensor_config import SensorConfig
from sim import errors, sensors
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
    follower: RouteFollower | None = None  # the route layer, when it was on
    statuses: list | None = None  # its status per tick


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum())


def run_scenario(name: str, target=TARGET, max_time: float | None = None, tol: float = 0.2,
                 settings: ControlSettings | None = None, beams: int = 181, route: RouteSettings | None = None,
                 scenario_dir: Path = SCENARIOS, unmapped: int = 0, laser_model: SensorConfig | None = None) -> Run:
    """The paper's dynamics alone, or with the route layer when ``route`` is given.

    unmapped: the scenario's last this many obstacles are in the world but not in the route
    layer's map (an obstacle the map does not know). laser_model: the simulator's laser error
    models (bias, pattern, outliers, mixed pixels, latency; sim/errors.py), else noise only."""
    sc = load_scenario(scenario_dir / f"{name}.toml")
    dt = 1.0 / sc.rate
    world = World.from_scenario(sc, np.random.default_rng(sc.seed))
    laser = sensors.LaserConfig(beams=beams)
    laser_rng = np.random.default_rng(5)
    laser_errors = errors.draw_errors(laser_model, beams, np.random.default_rng(7)).laser if laser_model is not None else None
    rng = np.random.default_rng(6)
    settings = settings or ControlSettings()
    state = initial_state()
    plan = {"phase": "move", "task": 0, "platform_target": np.asarray(target, float), "tool_target": None,
            "visual_servo": False}
    weights = {"w_mobile": 1.0, "w_acquisition": 0.0, "w_retract": 1.0}
    map_sc = dataclasses.replace(sc, obstacles=sc.obstacles[:len(sc.obstacles) - unmapped])
    follower = RouteFollower(map_sc, route) if route is not None else None
    path, modes, statuses, collided = [], [], [], False
    t_reached = math.inf
    for _ in range(int((max_time or sc.max_time) / dt)):
        p = world.platform
        pose = {"x": p.x, "y": p.y, "theta": p.theta}
        scan = sensors.scan_message(world, laser, laser_rng, laser_model, laser_errors, dt)
        res = guided_step(follower, state, TickInputs(pose, scan, plan, weights), dt, settings, rng, world.t)
        state = res.state
        modes.append(res.mode)
        if follower is not None:
            statuses.append(follower.status)
            if follower.status == "unreachable":
                break
        world.step(Commands(wheels=(res.wheels["u_left"], res.wheels["u_right"])), dt)
        path.append((world.platform.x, world.platform.y, world.platform.theta))
        collided |= world.collision
        if math.hypot(world.platform.x - target[0], world.platform.y - target[1]) < tol:
            t_reached = world.t
            break
    return Run(math.isfinite(t_reached), t_reached, float(world.min_platform_clearance), collided,
               np.array(path), modes, follower, statuses)
