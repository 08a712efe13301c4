"""Arriving facing the object (shared/dynamics/arrival.py): the maths, without a network."""

import math

import pytest

from shared.dynamics import arrival
from shared.dynamics.params import PlatformParams


def test_facing_heading_points_from_the_stand_point_to_the_tool_target():
    assert arrival.facing_heading((1.0, 1.0), (1.0, 2.0)) == pytest.approx(math.pi / 2)
    assert arrival.facing_heading((1.0, 1.0), (0.0, 1.0)) == pytest.approx(math.pi)
    assert arrival.facing_heading((1.0, 1.0), (1.05, 1.0)) is None  # too close to say
    assert arrival.facing_heading(None, (1.0, 1.0)) is None
    assert arrival.facing_heading((1.0, 1.0), (float("nan"), 1.0)) is None


def test_eq4_to_6_distance_is_the_paper_s_on_the_way_and_counts_the_heading_error_once_arrived():
    from shared.dynamics.params import TopLevelParams
    from shared.dynamics.toplevel import acquisition_advantage, mobile_advantage

    assert arrival.approach_distance(0.5, 0.0, 2.0, arrived=False) == 0.5
    assert arrival.approach_distance(0.05, 0.0, None, arrived=True) == 0.05  # no heading: the paper
    assert arrival.approach_distance(0.05, 0.0, 0.05, arrived=True) == 0.0  # arrived and facing: arrived
    assert arrival.approach_distance(0.05, 0.0, math.pi / 2, arrived=True) == pytest.approx(2.0 * (math.pi / 2 - 0.1))
    # the shorter way round: 350 deg vs 10 deg is 20 deg apart
    assert arrival.approach_distance(0.0, math.radians(350), math.radians(10), arrived=True) == pytest.approx(
        2.0 * (math.radians(20) - 0.1))
    p = TopLevelParams()
    # 30 deg off: Mobile on (the base turns) and Acquisition against (the arm stays at home)
    d = arrival.approach_distance(0.02, 0.0, math.radians(30), arrived=True)
    assert mobile_advantage(d, p) > 0.9 and acquisition_advantage(d, p) < 0.0
    # 5 deg off: Mobile off and Acquisition on (the paper's arrival)
    d = arrival.approach_distance(0.02, 0.0, math.radians(5), arrived=True)
    assert mobile_advantage(d, p) < 0.0 and acquisition_advantage(d, p) > 0.9


def test_arrival_latches_within_the_radius_and_lets_go_when_pushed_off_or_the_target_moves():
    a = arrival.Arrival()
    assert not a.update((1.0, 1.0), 0.5)
    assert not a.update((1.0, 1.0), 0.12)
    assert a.update((1.0, 1.0), 0.09)
    assert a.update((1.0, 1.0), 0.2)  # inside the 0.25 m it left: still arrived
    assert not a.update((1.0, 1.0), 0.3)  # pushed off
    assert a.update((1.0, 1.0), 0.05)
    assert not a.update((2.0, 1.0), 0.2)  # another target
    assert not a.update(None, 0.0)


def test_turning_in_place_has_the_same_hysteresis():
    assert arrival.arrival_target(0.3, 0.5, 1.0, turning=False) == (0.3, "none")
    assert arrival.arrival_target(0.3, 0.08, 1.0, turning=False) == (pytest.approx(1.0), "turn")
    assert arrival.arrival_target(0.3, 0.2, 1.0, turning=True) == (pytest.approx(1.0), "turn")
    assert arrival.arrival_target(0.3, 0.2, 1.0, turning=False) == (0.3, "none")
    assert arrival.arrival_target(0.3, 0.08, None, turning=True) == (0.3, "none")
    # facing within the tolerance: the heading is the target direction, and no turn in place (the paper's arrival)
    assert arrival.arrival_target(0.3, 0.08, 1.0, turning=False, theta=0.95) == (pytest.approx(1.0), "face")
    # turning goes on down to half the tolerance
    assert arrival.arrival_target(0.3, 0.08, 1.0, turning=True, theta=0.93) == (pytest.approx(1.0), "turn")
    assert arrival.arrival_target(0.3, 0.08, 1.0, turning=True, theta=0.96) == (pytest.approx(1.0), "face")


def test_turn_rate_is_eq13_near_the_heading_within_the_yaw_limit_and_turns_from_behind():
    p = PlatformParams()
    assert arrival.turn_rate(0.0, 0.1, p) == pytest.approx(p.lambda_tar_phi * math.sin(0.1), rel=2e-3)
    assert abs(arrival.turn_rate(0.0, math.pi / 2, p)) <= p.yaw_rate_max
    assert arrival.turn_rate(0.2, 0.2, p) == 0.0
    # facing almost exactly away: Eq. 13's sin would give 0.06 rad/s here; this turns at the limit
    assert arrival.turn_rate(0.0, 3.1, p) == pytest.approx(min(p.yaw_rate_max, p.lambda_tar_phi * 3.1))
    assert arrival.turn_rate(0.0, -3.1, p) == pytest.approx(-min(p.yaw_rate_max, p.lambda_tar_phi * 3.1))
