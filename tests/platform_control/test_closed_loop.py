"""The step in closed loop with the simulator's world and laser (in process, no network).

Each case checks the behaviour the issue asks for; the figures are in docs/platform_control.md.
"""

import numpy as np

from shared.dynamics import PlatformParams
from tests.platform_control.closed_loop import TARGET, run_scenario

D_S = 0.25


def _y_at(path, x):
    i = int(np.argmin(np.abs(path[:, 0] - x)))
    return path[i, 1]


def test_reaches_the_target_in_an_empty_room():
    r = run_scenario("empty")
    assert r.reached and not r.collided
    assert r.time_to_target < 15.0  # 7.5 m at up to 1 m/s, slowing as 0.25 d_tar on the last 4 m
    assert np.abs(r.path[:, 1] - TARGET[1]).max() < 0.05


def test_goes_around_a_single_obstacle_on_the_straight_line():
    r = run_scenario("obstacle")
    assert r.reached and not r.collided
    assert abs(_y_at(r.path, 4.5) - 3.0) > 0.3 + 0.4  # passed beside the pillar, not through it
    assert r.min_clearance > 0.8 * D_S


def test_passes_through_a_gap_that_leaves_the_safety_distance():
    r = run_scenario("gap_wide")
    assert r.reached and not r.collided
    assert 2.25 < _y_at(r.path, 4.5) < 3.75  # through the gap
    # The gap allows 0.35 m per side. With the way through it free (Eq. 18 on the way) the target
    # leads, and the platform keeps its safety distance D_s = 0.2 m rather than centring itself.
    assert r.min_clearance > PlatformParams().safety_distance


def test_goes_around_a_gap_that_is_too_narrow():
    r = run_scenario("gap_narrow")
    assert r.reached and not r.collided
    y = _y_at(r.path, 4.5)
    assert y < 1.5 or y > 4.5  # around the pair of boxes, not through the 1.0 m gap


def test_a_mover_crossing_the_path_causes_no_collision():
    r = run_scenario("mover")
    assert r.reached and not r.collided
    assert r.min_clearance > 0.0
