"""The global planner (shared/planning): inflated clearance, no route when none, replanning."""

import math

import numpy as np
import pytest

from shared import robot
from shared.planning import NoRoute, grid_from_scenario, plan_route
from shared.planning.grid import MARGIN, map_clearance
from shared.scenario import DEFAULT_SCENARIO, load_scenario

ROOM = """name = "planner"
seed = 1
max_time = 10.0
rate = 20.0

[robot]
start = [%s, %s, %s]
""" + "".join(f"""
[[walls]]
from = {a}
to = {b}
""" for a, b in [([0.0, 0.0], [8.0, 0.0]), ([8.0, 0.0], [8.0, 6.0]), ([8.0, 6.0], [0.0, 6.0]), ([0.0, 6.0], [0.0, 0.0])])

INFLATION = robot.FOOTPRINT_RADIUS + MARGIN


def _scenario(tmp_path, obstacles: str, start=(1.0, 3.0, 0.0)):
    """An 8 m x 6 m room with the given [[obstacles]] (TOML)."""
    path = tmp_path / "planner.toml"
    path.write_text(ROOM % start + obstacles)
    return load_scenario(path)


def _route_clearance(sc, wp) -> float:
    """Least map clearance of the route's legs, sampled every centimetre."""
    pts = np.vstack([a + t * (b - a) for a, b in zip(wp[:-1], wp[1:]) for t in np.linspace(0, 1, 200)])
    return float(map_clearance(sc, pts[:, 0], pts[:, 1]).min())


def test_a_route_round_the_table_keeps_the_inflated_clearance():
    sc = load_scenario(DEFAULT_SCENARIO)
    grid = grid_from_scenario(sc)
    route = plan_route(grid, (3.12, 3.0), (6.2, 1.5))  # from the pick stand point to beyond the table
    wp = route.waypoints
    assert np.allclose(wp[0], [3.12, 3.0]) and np.allclose(wp[-1], [6.2, 1.5])
    assert len(wp) >= 3  # the straight line crosses the table
    # every leg keeps the footprint plus the margin from the map (less half a cell: the grid)
    assert _route_clearance(sc, wp[1:]) >= INFLATION - grid.resolution / 2
    assert route.length >= math.dist(wp[0], wp[-1])


def test_a_straight_free_way_is_one_leg():
    sc = load_scenario(DEFAULT_SCENARIO)
    route = plan_route(grid_from_scenario(sc), (1.0, 3.0), (3.12, 3.0))
    assert len(route.waypoints) == 2 and route.length == pytest.approx(2.12)


def test_a_gap_narrower_than_footprint_and_margin_is_avoided_a_wider_one_is_taken(tmp_path):
    # two boxes across the way, 0.85 m apart: narrower than 2 (R + margin) = 0.90 m; 1.2 m round them
    narrow = _scenario(tmp_path, """
[[obstacles]]
shape = "box"
center = [4.5, 1.8875]
size = [0.4, 1.375]

[[obstacles]]
shape = "box"
center = [4.5, 4.1125]
size = [0.4, 1.375]
""")
    route = plan_route(grid_from_scenario(narrow), (1.0, 3.0), (7.0, 3.0))
    assert np.abs(route.waypoints[:, 1] - 3.0).max() > 1.0  # round the boxes
    assert _route_clearance(narrow, route.waypoints[1:]) >= INFLATION - 0.025
    (tmp_path / "w").mkdir()
    wide = _scenario(tmp_path / "w", """
[[obstacles]]
shape = "box"
center = [4.5, 1.85]
size = [0.4, 1.3]

[[obstacles]]
shape = "box"
center = [4.5, 4.15]
size = [0.4, 1.3]
""")  # a 1.0 m gap: footprint + 0.2 m, driven through
    route = plan_route(grid_from_scenario(wide), (1.0, 3.0), (7.0, 3.0))
    assert np.abs(route.waypoints[:, 1] - 3.0).max() < 0.1


def test_no_route_when_the_goal_is_walled_off(tmp_path):
    sc = _scenario(tmp_path, """
[[obstacles]]
shape = "box"
center = [5.0, 3.0]
size = [0.2, 6.0]
""")
    with pytest.raises(NoRoute):
        plan_route(grid_from_scenario(sc), (1.0, 3.0), (7.0, 3.0))
    with pytest.raises(NoRoute):  # a goal inside an obstacle, no free cell near it
        plan_route(grid_from_scenario(load_scenario(DEFAULT_SCENARIO)), (1.0, 3.0), (4.0, 3.0))


def test_replanning_when_cells_become_blocked():
    sc = load_scenario(DEFAULT_SCENARIO)
    grid = grid_from_scenario(sc)
    first = plan_route(grid, (1.0, 1.0), (1.0, 5.0))
    assert len(first.waypoints) == 2  # straight up the free left side of the room
    grid.blocked = grid.block_disc((1.0, 3.0), 0.3 + grid.inflation)  # something the map does not hold
    second = plan_route(grid, (1.0, 1.0), (1.0, 5.0))
    assert len(second.waypoints) >= 3 and second.length > first.length
    pts = np.vstack([a + t * (b - a) for a, b in zip(second.waypoints[:-1], second.waypoints[1:])
                     for t in np.linspace(0, 1, 100)])
    assert np.hypot(pts[:, 0] - 1.0, pts[:, 1] - 3.0).min() >= 0.3 + grid.inflation - grid.resolution
    ys = grid.origin[1] + grid.resolution * np.arange(grid.shape[1])
    grid.blocked = np.zeros(grid.shape, bool)
    grid.blocked[:, np.abs(ys - 3.0) < 0.2] = True  # a band across the whole room
    with pytest.raises(NoRoute):
        plan_route(grid, (1.0, 1.0), (1.0, 5.0))
    grid.blocked[:] = False  # cleared again: the straight way is back
    assert len(plan_route(grid, (1.0, 1.0), (1.0, 5.0)).waypoints) == 2


def test_a_start_closer_to_a_wall_than_the_inflation_still_gets_a_route():
    sc = load_scenario(DEFAULT_SCENARIO)
    route = plan_route(grid_from_scenario(sc), (0.42, 3.0), (2.0, 3.0))
    assert np.allclose(route.waypoints[0], [0.42, 3.0]) and np.allclose(route.waypoints[-1], [2.0, 3.0])
