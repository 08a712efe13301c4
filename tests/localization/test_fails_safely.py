"""Localization under the simulator's realistic error models: consistent, bounded, and honest when lost.

Pure (no network): the real sim World with the [sensors] error models drives, the filter runs with
the map distance field, so the consistency check and the relocalization are exercised.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.localization.lines import map_lines_from_segments
from services.localization.relocalize import distance_field
from services.localization.step import LocalizerParams, ScanReading, initial_state, localize_step, reported_cov
from shared.scenario import DEFAULT_SCENARIO, load_scenario, parse_scenario
from sim import errors, sensors
from tests.localization.realdrive import DT, make_world, real_drive

SC = load_scenario(DEFAULT_SCENARIO)  # realistic by default
ROOM_ROUTE = np.array([[2.5, 4.8], [6.2, 4.8], [6.2, 3.2], [5.8, 0.8], [2.0, 0.8], [1.5, 3.0]])
CHI2_3DOF_95 = 7.815


def setup(sc):
    lines = map_lines_from_segments(np.array([[w.start, w.end] for w in sc.walls]))
    params = LocalizerParams.for_sensors(sc.sensors)
    return lines, params, distance_field(sc.segments(), sc.circles(), params.match)


def run(sc, steps, pose, std, mode="confirming"):
    lines, params, field = setup(sc)
    state = initial_state(pose, std, mode)
    state.last_dist = np.zeros(2)
    out = []
    for s in steps:
        state, rep = localize_step(state, s.odom, s.scan, lines, params, field)
        e = state.mean - s.truth
        e[2] = math.remainder(e[2], 2 * math.pi)
        out.append((e, reported_cov(state.cov, params), rep))  # the covariance state/pose carries
    return state, out


def test_realistic_long_drive_is_accurate_and_consistent():
    steps = real_drive(SC, ROOM_ROUTE, 900, seed=3)  # 45 s, once round the room
    state, out = run(SC, steps, SC.robot.start, np.array([0.2, 0.2, math.radians(5.0)]))
    err = np.array([e for e, _, _ in out])
    nees = np.array([e @ np.linalg.solve(c, e) for e, c, _ in out])
    pos = np.hypot(err[:, 0], err[:, 1])
    assert math.sqrt(np.mean(pos**2)) <= 0.03 and pos.max() <= 0.08
    assert math.degrees(math.sqrt(np.mean(err[:, 2] ** 2))) <= 0.5
    # consistent: the NEES (3 dof) lies below its 95 % chi-square bound at least 90 % of the time, and the
    # filter is not hiding behind a huge covariance either (mean NEES well above zero)
    assert np.mean(nees <= CHI2_3DOF_95) >= 0.9, np.mean(nees <= CHI2_3DOF_95)
    assert 0.5 <= nees[20:].mean() <= 4.5, nees.mean()
    tracking = np.array([r.tracking for _, _, r in out])
    assert tracking[10:].mean() >= 0.97
    assert not np.any(tracking & (pos > 0.2))


def test_covariance_stays_bounded_while_a_wall_is_hidden_behind_cabinets_for_60s():
    # A row of cabinets 10 cm in front of the right wall (x = 8), not in the map: the wall's line is
    # found 10 cm off and gated. The filter inflates only along x and only to its bound; it never blows
    # up (the old filter doubled P every 5 scans, reaching 1e26 and then jumping 4.4 m).
    lines, params, field = setup(SC)
    world, errs = make_world(SC, 5)
    world.platform = replace(world.platform, x=5.5, y=3.8, theta=0.3)
    cabinets = np.array([[[7.9, 1.0], [7.9, 5.0]]])
    cfg = SC.sensors
    laser = sensors.LaserConfig(range_max=cfg.laser_range_max, resolution=cfg.laser_resolution)
    angles = laser.angles()
    origin, heading = sensors.laser_pose(world)
    from sim.laser import cast_scan

    exact = cast_scan(origin, heading, angles, np.vstack([world.scenario.segments(), cabinets]),
                      world.scenario.circles(), laser.range_max)
    rng = np.random.default_rng(2)
    truth = np.array([world.platform.x, world.platform.y, world.platform.theta])
    state = initial_state(truth, np.array([0.01, 0.01, math.radians(0.5)]), "confirming")
    state.last_dist = np.zeros(2)
    from services.localization.step import OdomReading

    odom = OdomReading(np.zeros(2), np.zeros(2), DT)
    max_std = 0.0
    tracked_off = 0
    for _ in range(int(60.0 / DT)):
        r = errors.corrupt_ranges(exact, laser.range_max, cfg.laser_noise, cfg.laser_resolution, cfg, errs.laser, rng)
        scan = ScanReading(r, float(angles[0]), float(angles[1] - angles[0]), laser.range_max)
        state, rep = localize_step(state, odom, scan, lines, params, field)
        max_std = max(max_std, math.sqrt(np.linalg.eigvalsh(reported_cov(state.cov, params)[:2, :2]).max()))
        off = np.linalg.norm(state.mean[:2] - truth[:2])
        tracked_off += int(rep.tracking and off > 0.2)
    assert max_std <= params.inflate_max_rho_std * 1.5, max_std
    assert math.sqrt(state.cov[2, 2]) <= params.inflate_max_heading_std * 1.5
    assert state.counters.get("cov_inflated", 0) >= 1  # it did inflate, and stayed bounded
    assert tracked_off == 0
    # the map is wrong by the cabinets' 10 cm along x: the estimate stays within that, never beyond
    assert np.linalg.norm(state.mean[:2] - truth[:2]) < 0.12


CORRIDOR = {
    "name": "corridor", "seed": 1, "max_time": 60.0, "rate": 20.0,
    "robot": {"start": [2.0, 1.2, 0.0]},
    "walls": [{"from": [0.0, 0.0], "to": [12.0, 0.0]}, {"from": [12.0, 0.0], "to": [12.0, 2.4]},
              {"from": [12.0, 2.4], "to": [0.0, 2.4]}, {"from": [0.0, 2.4], "to": [0.0, 0.0]}],
    # door frames and a cupboard along the walls, unevenly spaced: the corridor is not periodic
    "obstacles": [{"shape": "box", "center": [3.1, 0.1], "size": [0.2, 0.2]},
                  {"shape": "box", "center": [5.9, 2.3], "size": [0.6, 0.2]},
                  {"shape": "box", "center": [7.2, 0.1], "size": [0.2, 0.2]},
                  {"shape": "circle", "center": [9.6, 2.2], "radius": 0.15}],
}


def first(flags, start=0):
    for i in range(start, len(flags)):
        if flags[i]:
            return i
    return None


@pytest.mark.parametrize("case", ["corridor_1m", "room_45deg"])
def test_kidnap_is_detected_and_recovered_within_10s(case):
    if case == "corridor_1m":
        sc = parse_scenario(CORRIDOR, "corridor.toml")
        steps = real_drive(sc, np.array([[10.5, 1.2], [2.0, 1.2]]), 300, seed=4, speed=0.4)
        wrong = sc.robot.start + np.array([1.0, 0.0, 0.0])
    else:
        sc = SC
        steps = real_drive(sc, ROOM_ROUTE, 300, seed=6, speed=0.4)
        wrong = sc.robot.start + np.array([0.0, 0.0, math.radians(45.0)])
    # the filter is told a wrong pose, confidently
    state, out = run(sc, steps, wrong, np.array([0.05, 0.05, math.radians(2.0)]))
    pos = np.array([np.hypot(e[0], e[1]) for e, _, _ in out])
    head = np.array([abs(e[2]) for e, _, _ in out])
    tracking = np.array([r.tracking for _, _, r in out])
    events = [(k, r.event) for k, (_, _, r) in enumerate(out) if r.event.startswith("lost") or r.event == "relocalized"]
    off = (pos > 0.2) | (head > math.radians(10.0))
    # never reported as tracking while more than 0.2 m (or 10°) off
    assert not np.any(tracking & off), np.nonzero(tracking & off)[0][:5]
    assert any(e.startswith("lost") for _, e in events), events
    back = first(tracking & ~off)
    assert back is not None and back * DT <= 10.0, (back, events)
    assert np.all(pos[back:] < 0.08) and tracking[back:].mean() > 0.95
