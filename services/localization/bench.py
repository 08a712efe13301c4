"""``mobman bench`` stage: one localization update per scan, against odometry prediction alone (its floor).

Run: python -m services.localization.bench [--quick]. The simulator's world (default scenario, its
sensor profile) drives a slow arc from the start; its odometry and scans are recorded first, then
``localize_step`` runs over them in order with the map field, as the service runs it.
"""

from __future__ import annotations

import time

import numpy as np

from services.localization.lines import map_lines_from_segments
from services.localization.relocalize import distance_field
from services.localization.step import LocalizerParams, OdomReading, ScanReading, initial_state, localize_step
from shared.benchmark import Row, row, stage_main
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import errors, sensors
from sim.world import Commands, World


def recorded_drive(ticks: int) -> list[tuple[OdomReading, ScanReading]]:
    sc = load_scenario(DEFAULT_SCENARIO)
    cfg, dt = sc.sensors, 1.0 / sc.rate
    errs = errors.draw_errors(cfg, 181, np.random.default_rng([sc.seed, 3]))
    world = World.from_scenario(errors.world_from_map(sc, cfg, np.random.default_rng([sc.seed, 4])),
                                np.random.default_rng([sc.seed, 0]))
    laser = sensors.LaserConfig(range_max=cfg.laser_range_max, resolution=cfg.laser_resolution, range_std=cfg.laser_noise)
    rng = np.random.default_rng([sc.seed, 1])
    out = []
    for k in range(ticks):
        odom = sensors.odom_message(world)
        scan = sensors.scan_message(world, laser, rng, cfg, errs.laser, dt)
        out.append((OdomReading(np.array([odom["dist_left"], odom["dist_right"]]),
                                np.array([odom["v_left"], odom["v_right"]]), dt),
                    ScanReading(scan["ranges"], scan["angle_min"], scan["angle_increment"], scan["range_max"])))
        u = 0.4 if k > 10 else 0.0  # rev/s: a slow arc
        world.step(Commands(wheels=(u, 1.1 * u), qd=np.zeros(7), close=False), dt)
    return out


def run(quick: bool) -> list[Row]:
    sc = load_scenario(DEFAULT_SCENARIO)
    drive = recorded_drive(150 if quick else 600)
    lines = map_lines_from_segments(np.array([[w.start, w.end] for w in sc.walls]).reshape(-1, 2, 2))
    params = LocalizerParams.for_sensors(sc.sensors)
    field = distance_field(sc.segments(), sc.circles(), params.match)
    std = np.array([0.05, 0.05, np.radians(2.0)])
    results = {}
    for name, with_scan in (("update", True), ("predict", False)):
        state = initial_state(np.asarray(sc.robot.start, dtype=float), std)
        times = []
        for odom, scan in drive:
            t0 = time.perf_counter()
            state, _ = localize_step(state, odom, scan if with_scan else None, lines, params, field)
            times.append(time.perf_counter() - t0)
        results[name] = times[10:]
    return [
        row("localization update per scan", results["update"], floor="localization: odometry prediction only",
            note="predict + line extraction + EKF updates + track check"),
        row("localization: odometry prediction only", results["predict"]),
    ]


if __name__ == "__main__":
    raise SystemExit(stage_main(run))
