"""The route layer in closed loop with the simulator's world and laser (in process, no network).

One run per scenario of tests/platform_control/route_scenarios/ (cached for the module); each
must reach its target without a collision. Figures per scenario: docs/platform_control.md.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from services.platform_control.route import RouteSettings
from shared.sensor_config import PROFILES
from tests.platform_control.closed_loop import Run, run_scenario

ROUTE_SCENARIOS = run_scenario.__globals__["SCENARIOS"].with_name("route_scenarios")
# scenario -> (target, obstacles at the end of the file that the route layer's map lacks)
CASES = {
    "u_trap": ((8.5, 3.0), 0),
    "pillar_gap": ((8.5, 0.8), 0),
    "facing_wall": ((8.5, 3.0), 0),
    "behind": ((1.5, 3.0), 0),
    "corridor": ((8.5, 3.0), 0),
    "blocked": ((8.5, 4.0), 1),
    "doorway": ((8.5, 3.0), 0),
    "doorway_pass": ((8.5, 3.0), 0),
}


@functools.cache
def routed(name: str, max_time: float = 120.0) -> Run:
    target, unmapped = CASES.get(name, ((8.5, 3.0), 1))
    return run_scenario(name, target=target, max_time=max_time, route=RouteSettings(), scenario_dir=ROUTE_SCENARIOS,
                        unmapped=unmapped)


def _y_at(path, x):
    return path[int(np.argmin(np.abs(path[:, 0] - x))), 1]


@pytest.mark.parametrize("name", sorted(CASES))
def test_reaches_the_target_without_collision(name):
    r = routed(name)
    assert r.reached and not r.collided, (name, r.follower.status, r.follower.unreachable_reason)
    assert r.min_clearance > 0.02


@pytest.mark.parametrize("name", sorted(CASES))
def test_reaches_the_target_with_the_realistic_laser(name):
    # bias, fixed pattern, outliers and mixed pixels (sim/errors.py): mixed pixels remembered as
    # obstacles walled the corridor in (no route, then a collision in a recovery) before the route
    # layer left them out
    target, unmapped = CASES[name]
    r = run_scenario(name, target=target, max_time=120.0, route=RouteSettings(), scenario_dir=ROUTE_SCENARIOS,
                     unmapped=unmapped, laser_model=PROFILES["realistic"])
    assert r.reached and not r.collided, (name, r.follower.status, r.follower.unreachable_reason)
    assert r.min_clearance > 0.02


def test_the_papers_dynamics_alone_stay_in_the_u_trap():
    # the contrast the route layer is for: 60 s of the reactive layer alone do not get out
    r = run_scenario("u_trap", target=CASES["u_trap"][0], max_time=60.0, scenario_dir=ROUTE_SCENARIOS)
    assert not r.reached
    assert routed("u_trap").time_to_target < 45.0


def test_the_corridor_is_driven_through():
    assert abs(_y_at(routed("corridor").path, 5.0) - 3.0) < 0.3


def test_an_obstacle_missing_from_the_map_is_seen_and_the_route_replanned():
    r = routed("blocked")
    assert r.follower.replans >= 2
    assert _y_at(r.path, 5.0) < 1.3  # the lower passage, not the upper one the crate closes


def test_a_person_standing_in_the_door_makes_it_take_the_other_door():
    assert _y_at(routed("doorway").path, 5.0) > 4.6


def test_a_person_pacing_in_the_only_door_is_waited_for_then_passed():
    r = routed("doorway_pass")
    assert "blocked" in r.statuses or "waiting" in r.statuses
    assert abs(_y_at(r.path, 5.0) - 3.0) < 0.6  # through the door


def test_an_unreachable_target_is_reported_and_the_platform_stops():
    r = routed("sealed", max_time=60.0)  # a wall across the room that the map does not have
    assert not r.reached and not r.collided
    assert r.follower.status == "unreachable" and "blocked" in r.follower.unreachable_reason
    assert len(r.path) * 0.05 < 45.0  # it ended well before max_time
