"""The simulator's independent safety layer (sim/safety.py): whatever the commander says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared import kinematics, robot
from sim import safety
from sim.world import Commands, World
from tests.sim.scenario_helpers import base_dict, build

DT = 0.05
U_MAX = 0.99  # rev/s: the schema's wheel limit (1.02 rev/s) less a little, 1.5 m/s asked (clipped to 1.0)


def test_speed_cap_stops_the_base_within_the_free_distance():
    for free in (0.1, 0.5, 2.0):
        v = safety.speed_cap(free, DT)
        # one tick at v, then braking at A_MAX: exactly the room before the margin
        assert v * DT + v * v / (2 * robot.A_MAX) == pytest.approx(free - safety.PROTECTIVE_MARGIN)
    assert safety.speed_cap(safety.PROTECTIVE_MARGIN / 2, DT) == 0.0
    assert safety.speed_cap(math.inf, DT) == math.inf


def test_free_distance_ahead_of_the_footprint():
    angles = safety.protective_angles()
    ranges = np.full(angles.shape, 8.0)
    ranges[angles.size // 2] = 1.0  # a return 1 m straight ahead of the laser
    free = safety.free_distance_ahead(ranges, angles)
    assert free == pytest.approx(robot.LASER_MOUNT[0] + 1.0 - robot.FOOTPRINT_RADIUS)
    assert safety.free_distance_ahead(np.full(angles.shape, 8.0), angles) > 5.0


def test_a_commander_at_full_speed_towards_the_table_is_stopped_short_of_it():
    w = World.from_scenario(build(base_dict()))  # table's near edge at x = 3.6, the robot at x = 1 facing it
    for _ in range(200):
        w.step(Commands(wheels=(U_MAX, U_MAX)), DT)
    assert not w.collision and w.counters.collisions == 0
    assert abs(w.platform.v) < 1e-6  # at rest against the field
    gap = 3.6 - robot.FOOTPRINT_RADIUS - w.platform.x
    assert safety.PROTECTIVE_MARGIN * 0.5 <= gap <= 0.15
    assert w.counters.safety_platform_slowdowns > 0
    print(f"full-speed commander stopped {gap * 100:.1f} cm before the table; "
          f"{w.counters.safety_platform_slowdowns} ticks capped")


def test_the_arm_commanded_into_the_floor_is_held_clear():
    w = World.from_scenario(build(base_dict()))
    qd = np.zeros(7)
    qd[1] = kinematics.VELOCITY_LIMITS[1]  # shoulder forward at its limit: the arm swings down to the floor
    for _ in range(60):
        w.step(Commands(wheels=(0.0, 0.0), qd=qd), DT)
    assert w.counters.collisions == 0 and not w.collision
    assert w._arm_map_clearance(w.arm.q) >= 0.0
    assert w.counters.safety_arm_holds > 0
    print(f"arm held {w.counters.safety_arm_holds} ticks; map clearance {w._arm_map_clearance(w.arm.q) * 1000:.1f} mm")


def _cruise(w: World, v: float, lockstep: bool) -> None:
    u = v / (math.pi * robot.WHEEL_DIAMETER)
    while w.platform.v < v - 1e-9:
        w.step(Commands(wheels=(u, u)), DT)
    assert w.platform.v == pytest.approx(v)


@pytest.mark.parametrize("lockstep", [True, False])
def test_a_dead_commander_leaves_the_base_at_rest_within_half_a_second(lockstep):
    """From 0.4 m/s: lockstep, the missing command brakes at once; realtime, after the bridge's 0.2 s
    time-out. Both at robot.EMERGENCY_DECEL (simulated time, the sim's own state)."""
    data = base_dict()
    data["obstacles"] = []  # open floor: the protective field plays no part
    data["robot"]["start"] = [0.5, 3.0, 0.0]
    data["objects"], data["tasks"] = [], []
    w = World.from_scenario(build(data))
    _cruise(w, 0.4, lockstep)
    t_dead = w.t
    while abs(w.platform.v) > 1e-9:
        w.step(Commands(wheels=(0.0, 0.0), wheels_lost=True) if lockstep else Commands(), DT)
    stop_s = w.t - t_dead
    print(f"{'lockstep' if lockstep else 'realtime'}: at rest {stop_s:.2f} s after the commander's last command")
    assert stop_s <= 0.5
    assert stop_s == pytest.approx((0.0 if lockstep else robot.BRIDGE_COMMAND_TIMEOUT) + 0.4 / robot.EMERGENCY_DECEL,
                                   abs=DT + 1e-9)
