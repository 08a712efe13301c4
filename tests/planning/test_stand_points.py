"""Stand points by the way there: the side of a surface the platform can reach, not the side facing it."""

import numpy as np

from services.coordinator import grasping
from shared.planning import grid_from_scenario, travel_distances
from shared.scenario import load_scenario
from tests.planning.test_planner import ROOM


def _box(cx, cy, sx, sy):
    return f'\n[[obstacles]]\nshape = "box"\ncenter = [{cx}, {cy}]\nsize = [{sx}, {sy}]\nheight = 0.75\n'


def test_the_reachable_side_of_a_table_is_chosen(tmp_path):
    # a narrow table (x 3.8 .. 4.2) with the object in its middle; its left side, the one facing
    # the start, is closed in by three boxes: only the right side can be driven to
    text = ROOM % (1.0, 3.0, 0.0) + _box(4.0, 3.0, 0.4, 0.8) + _box(3.1, 1.9, 1.6, 0.2) + _box(3.1, 4.1, 1.6, 0.2) \
        + _box(2.3, 3.0, 0.2, 2.4)
    (tmp_path / "s.toml").write_text(text)
    sc = load_scenario(tmp_path / "s.toml")
    obj, start = np.array([4.0, 3.0]), np.array([1.0, 3.0])
    straight = grasping.stand_point(sc, obj, start)
    assert straight[0] < obj[0]  # by the straight line: the closed-in side
    grid = grid_from_scenario(sc)
    dist = travel_distances(grid, start)
    assert not np.isfinite(dist[grid.cell(straight)])
    by_travel = grasping.stand_point(sc, obj, start, travel=lambda p: dist[grid.cell(p)])
    assert by_travel[0] > obj[0] and np.isfinite(dist[grid.cell(by_travel)])
    assert grasping.clearance(sc, by_travel) >= grasping.STAND_CLEARANCE
