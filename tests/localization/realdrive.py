"""A drive of the simulated robot with the simulator's own error models (the [sensors] profile), no network.

The real ``sim.world.World`` with the map errors, wheel-scale and track-width errors, slip and
the laser models of ``sim/errors.py`` (``realistic`` unless told otherwise) drives a route with a
simple pursuit on the true pose; each step gives the odometry and scan readings the localization
service would get, and the truth. The filter under test never sees the drawn error values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from services.localization.step import OdomReading, ScanReading
from shared.robot import WHEEL_DIAMETER, WHEELBASE
from shared.scenario import Scenario
from sim import errors, sensors
from sim.platform import WheelErrors
from sim.world import Commands, World

DT = 0.05


class RealStep(NamedTuple):
    truth: np.ndarray
    odom: OdomReading
    scan: ScanReading


def make_world(sc: Scenario, seed: int) -> tuple[World, errors.SensorErrors]:
    cfg = sc.sensors
    errs = errors.draw_errors(cfg, 181, np.random.default_rng([seed, 3]))
    world = World.from_scenario(errors.world_from_map(sc, cfg, np.random.default_rng([seed, 4])),
                                np.random.default_rng([seed, 0]))
    odo = errs.odometry
    world.wheel_errors = WheelErrors(odo.wheel_scale, odo.track_scale, odo.slip_accel, odo.gyro_bias)
    return world, errs


def real_drive(sc: Scenario, route: np.ndarray, n_steps: int, seed: int = 1, speed: float = 0.5,
               scan_filter: Callable[[int, World, np.ndarray], np.ndarray] | None = None) -> list[RealStep]:
    """n_steps of DT along route (K, 2) (looping), with the scenario's [sensors] error models.

    scan_filter(k, world, ranges) -> ranges may alter a scan (occlude a wall).
    """
    world, errs = make_world(sc, seed)
    cfg = sc.sensors
    laser = sensors.LaserConfig(range_max=cfg.laser_range_max, resolution=cfg.laser_resolution, range_std=cfg.laser_noise)
    rng = np.random.default_rng([seed, 1])
    target = 0
    out = []
    for k in range(n_steps):
        p = world.platform
        goal = route[target % len(route)]
        to_goal = goal - np.array([p.x, p.y])
        if np.linalg.norm(to_goal) < 0.3:
            target += 1
            goal = route[target % len(route)]
            to_goal = goal - np.array([p.x, p.y])
        err = math.remainder(math.atan2(to_goal[1], to_goal[0]) - p.theta, 2 * math.pi)
        omega = float(np.clip(2.0 * err, -1.0, 1.0))
        v = speed * max(0.0, math.cos(err)) ** 2
        u_l = (v - omega * WHEELBASE / 2) / (math.pi * WHEEL_DIAMETER)
        u_r = (v + omega * WHEELBASE / 2) / (math.pi * WHEEL_DIAMETER)
        world.step(Commands(wheels=(u_l, u_r)), DT)
        msg = sensors.scan_message(world, laser, rng, cfg, errs.laser, DT)
        ranges = msg["ranges"] if scan_filter is None else scan_filter(k, world, msg["ranges"])
        p = world.platform
        out.append(RealStep(
            np.array([p.x, p.y, p.theta]),
            OdomReading(np.array([p.dist_left, p.dist_right]), np.array([p.v_left, p.v_right]), DT),
            ScanReading(np.asarray(ranges), msg["angle_min"], msg["angle_increment"], msg["range_max"]),
        ))
    return out
