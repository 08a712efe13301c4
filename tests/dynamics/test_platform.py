"""Eq. 8-21: platform heading/speed dynamics, competition, wheels."""

import math

import numpy as np
import pytest

from shared import robot
from shared.dynamics import PlatformParams, body_velocity, initial_platform_state, platform_step, wheel_speeds
from shared.dynamics.exceptions import DynamicsError, ParameterError, ShapeError
from shared.dynamics.platform import (
    closest_obstacle_on_the_way,
    obstacle_advantage,
    obstacle_density,
    obstacle_heading_rates,
    obstacle_sigma,
    obstacle_speed_rates,
    obstacle_target_interaction,
    platform_competition,
    target_heading_rate,
    target_obstacle_interaction,
    target_speed_rate,
)

P = PlatformParams()


def test_target_terms_by_hand():
    assert target_heading_rate(0.2, 0.7, P) == pytest.approx(P.lambda_tar_phi * math.sin(0.5))  # Eq. 13
    assert target_speed_rate(0.3, 0.5, P) == pytest.approx(P.lambda_tar_v * (P.k_tar * 0.5 - 0.3))  # Eq. 14
    assert target_speed_rate(0.3, 50.0, P) == pytest.approx(P.lambda_tar_v * (P.v_max - 0.3))
    # speed_follows_heading: 90 deg off halves the desired speed, a target behind asks for ~none
    assert target_speed_rate(0.0, 50.0, P, math.radians(90.0)) == pytest.approx(P.lambda_tar_v * 0.5 * P.v_max)
    assert target_speed_rate(0.0, 50.0, P, math.radians(60.0)) == pytest.approx(P.lambda_tar_v * 0.75 * P.v_max)
    assert target_speed_rate(0.2, 50.0, P, math.pi) == pytest.approx(-P.lambda_tar_v * 0.2)
    literal = PlatformParams(speed_follows_heading=False)
    assert target_speed_rate(0.2, 50.0, literal, math.radians(170.0)) == pytest.approx(P.lambda_tar_v * (P.v_max - 0.2))


def test_obstacle_heading_by_hand_and_wrapped():
    d, psi, phi = 0.8, 0.1, 0.3
    sigma = math.asin((P.sigma_radius + P.safety_distance) / (P.sigma_radius + d))
    expected = P.lambda_obs_phi * 0.2 * math.exp(-P.c_obs * d) * math.exp(-0.04 / (2 * sigma**2))  # Eq. 15
    assert obstacle_heading_rates(phi, [d], [psi], P)[0] == pytest.approx(expected)
    # the same geometry one turn around gives the same (wrapped) value
    assert obstacle_heading_rates(phi + 2 * math.pi, [d], [psi - 2 * math.pi], P)[0] == pytest.approx(expected)
    assert obstacle_sigma([0.0, P.safety_distance], P) == pytest.approx([math.pi / 2, math.pi / 2])


def test_obstacle_speed_by_hand():
    p = PlatformParams(k_obs=0.5, v_min=0.05, lambda_obs_v=2.0)
    d = np.array([0.2, 1.0, 3.0])  # v_max,i = max(0.5 d, v_min) = 0.1, 0.5, 1.5
    assert obstacle_speed_rates(0.6, d, p) == pytest.approx([-2.0 * 0.5, -2.0 * 0.1, 0.0])
    assert obstacle_speed_rates(0.6, [0.02], p) == pytest.approx([-2.0 * (0.6 - 0.05)])  # floor v_min
    assert obstacle_speed_rates(0.0, d, P) == pytest.approx(np.full(3, P.lambda_obs_v * P.v_min))  # v < v_min


def test_competition_terms_by_hand():
    assert target_obstacle_interaction(1.0, 0.5, P) == pytest.approx(0.5 * (1 + math.tanh(P.r_gain * (2.0 - P.r_limit))))
    assert obstacle_advantage(2.0, P) == pytest.approx(math.tanh((2.0 - P.rho_0) / P.rho_0))  # Eq. 19
    assert obstacle_target_interaction(2.0, 0.25, P) == pytest.approx(
        0.5 * (1 + math.tanh((2.0 - P.rho_0_suppress) / P.sigma_rho)) * 0.75)  # Eq. 20, its own threshold
    assert obstacle_density([0.5, 0.25, 2.0], P) == pytest.approx(4.0)  # Eq. 21
    comp = platform_competition(2.0, 0.5, 2.0, False, P)
    assert comp.alpha[0] == -P.alpha_tar and comp.gamma[0, 0] == comp.gamma[1, 1] == 0.0


def test_wheels_by_hand_and_inverse():
    # v = 1 m/s, phi_dot = 0.5 rad/s: forward = 1/(pi 0.48), Delta = 0.5 0.54/(0.48 pi)
    ul, ur = wheel_speeds(0.5, 1.0)
    fwd, delta = 1.0 / (math.pi * robot.WHEEL_DIAMETER), 0.5 * robot.WHEELBASE / (robot.WHEEL_DIAMETER * math.pi)
    assert (ul, ur) == pytest.approx((fwd - delta / 2, fwd + delta / 2))
    assert body_velocity(ul, ur) == pytest.approx((0.5, 1.0))
    # wheel surface speed difference / wheelbase is the yaw rate
    assert (ur - ul) * math.pi * robot.WHEEL_DIAMETER / robot.WHEELBASE == pytest.approx(0.5)


def test_target_heading_is_a_stable_fixed_point():
    psi = 1.0
    assert target_heading_rate(psi, psi, P) == pytest.approx(0.0)
    slope = (target_heading_rate(psi + 1e-6, psi, P) - target_heading_rate(psi - 1e-6, psi, P)) / 2e-6
    assert slope == pytest.approx(-P.lambda_tar_phi)
    phi, state = -2.0, initial_platform_state(0.9)
    for _ in range(200):
        r = platform_step(state, phi, psi, 5.0, True, np.empty(0), np.empty(0), 0.05, P)
        state, phi = r.state, phi + 0.05 * r.phi_dot
    assert phi == pytest.approx(psi, abs=1e-3)


def test_single_obstacle_repels_within_its_range():
    d, psi = 0.6, 0.0
    sigma = float(obstacle_sigma([d], P)[0])
    for offset in np.linspace(0.05, sigma, 6):
        assert obstacle_heading_rates(psi + offset, [d], [psi], P)[0] > 0  # left of it: turn further left
        assert obstacle_heading_rates(psi - offset, [d], [psi], P)[0] < 0
    # far outside the range the repellor has faded
    far = obstacle_heading_rates(psi + 4 * sigma, [d], [psi], P)[0]
    assert abs(far) < 0.01 * abs(obstacle_heading_rates(psi + sigma, [d], [psi], P)[0])


def _gap_slope(clearance, d=1.0):
    """d f_obs/d phi at the middle of two obstacles placed so the straight path has this clearance."""
    R = P.sigma_radius
    beta = math.asin((clearance + R) / (R + d))  # path clearance = (R + d) sin(beta) - R
    f = lambda phi: obstacle_heading_rates(phi, [d, d], [beta, -beta], P).sum()
    return (f(1e-6) - f(-1e-6)) / 2e-6, f


@pytest.mark.parametrize("d", [0.5, 1.0, 2.5])
def test_gap_forms_an_attractor_exactly_when_it_leaves_the_safety_distance(d):
    ds = P.safety_distance
    slope_wide, f = _gap_slope(ds + 0.02, d)
    assert slope_wide < 0 and f(-0.01) > 0 > f(0.01)  # attractor in the middle
    slope_narrow, f = _gap_slope(ds - 0.02, d)
    assert slope_narrow > 0 and f(-0.01) < 0 < f(0.01)  # repellor: the robot goes around
    assert abs(_gap_slope(ds, d)[0]) < 1e-6  # the boundary is exactly D_s


def test_speed_follows_eq14_and_respects_limits():
    state = initial_platform_state(0.9)
    dt, v_prev = 0.05, 0.0
    for _ in range(400):
        r = platform_step(state, 0.0, 0.0, 1.0, True, np.empty(0), np.empty(0), dt, P)
        assert 0.0 <= r.v <= P.v_max and abs(r.v - v_prev) <= P.a_max * dt + 1e-12
        assert abs(r.phi_dot) <= P.yaw_rate_max
        v_prev, state = r.v, r.state
    assert r.v == pytest.approx(P.k_tar * 1.0, abs=1e-3)
    assert body_velocity(r.u_left, r.u_right) == pytest.approx((0.0, r.v), abs=1e-12)


def test_close_obstacle_wins_and_slows_the_platform():
    state = initial_platform_state(0.9)
    d = np.array([0.3])  # clearance 0.3 m straight ahead, target 4 m further
    for _ in range(100):
        r = platform_step(state, 0.0, 0.0, 4.0, True, d, np.array([0.0]), 0.05, P)
        state = r.state
    assert r.w[1] > 0.9 and r.w[0] < 0.1  # obstacle behaviour took over (Eq. 19-20)
    assert r.v == pytest.approx(max(P.k_obs * 0.3, P.v_min), abs=0.02)


def test_obstacles_on_the_way_to_the_target_by_hand():
    R, band = P.sigma_radius, P.sigma_radius + P.safety_distance  # 0.4, 0.6 m
    # Target 2 m straight ahead (psi_tar = 0). Obstacle centres given in the target frame.
    def d_psi(x, y):
        return math.hypot(x, y) - R, math.atan2(y, x)

    cases = [
        ((1.0, 0.59), True),    # beside the path, inside the swept band
        ((1.0, 0.61), False),   # just outside it
        ((1.0, -0.59), True),
        ((2.5, 0.0), True),     # beyond the target, within the band around the end point
        ((2.7, 0.0), False),
        ((0.05, 0.55), True),   # level with the platform, inside the band
        ((-0.3, 0.45), False),  # behind: driving to the target moves away from it
    ]
    for (x, y), on in cases:
        d, psi = d_psi(x, y)
        got = closest_obstacle_on_the_way(np.array([d]), np.array([psi]), 0.0, 2.0, P)
        assert (got == pytest.approx(d)) if on else got == math.inf, (x, y)
    # The closest of those on the way; rotating everything with psi_tar changes nothing.
    pts = [d_psi(1.5, 0.2), d_psi(0.5, 0.7), d_psi(1.2, -0.1)]
    d = np.array([a for a, _ in pts])
    psi = np.array([b for _, b in pts])
    assert closest_obstacle_on_the_way(d, psi, 0.0, 2.0, P) == pytest.approx(d[2])
    assert closest_obstacle_on_the_way(d, psi + 2.0, 2.0, 2.0, P) == pytest.approx(d[2])
    assert closest_obstacle_on_the_way(np.zeros(0), np.zeros(0), 0.0, 2.0, P) == math.inf


def test_a_wall_beside_a_free_way_does_not_suppress_the_target():
    # A wall 0.3 m to the left of the footprint, parallel to the way: Eq. 18 on the way leaves the
    # target in charge; with the paper's nearest-obstacle d_obs,min (eq18_on_the_way False) the
    # obstacle behaviour takes over and the target is suppressed (Eq. 20).
    ys = np.linspace(-3.0, 3.0, 61)
    d = np.hypot(ys, 0.7) - P.sigma_radius
    psi = np.arctan2(np.full_like(ys, 0.7), ys)
    literal = PlatformParams(eq18_on_the_way=False)
    for params, target_wins in ((P, True), (literal, False)):
        state = initial_platform_state(0.5)
        for _ in range(100):
            r = platform_step(state, 0.0, 0.0, 3.0, True, d, psi, 0.05, params)
            state = r.state
        assert (abs(r.w[0]) > 0.9 and abs(r.w[1]) < 0.2) if target_wins else abs(r.w[0]) < 0.1


def test_a_target_behind_is_turned_to_before_driving():
    # Facing east, target 3 m to the west-north-west: the platform turns first and drives only
    # once it faces the target, so it never gets farther than a few cm from where it stood.
    x, y, phi = 0.0, 0.0, 0.0
    tx, ty = -3.0, 0.3
    state = initial_platform_state(0.9)
    farthest = 0.0
    for _ in range(400):
        d_tar, psi = math.hypot(tx - x, ty - y), math.atan2(ty - y, tx - x)
        r = platform_step(state, phi, psi, d_tar, True, np.zeros(0), np.zeros(0), 0.05, P)
        state = r.state
        phi += r.phi_dot * 0.05
        x, y = x + r.v * math.cos(phi) * 0.05, y + r.v * math.sin(phi) * 0.05
        farthest = max(farthest, x)
    assert farthest < 0.1 and math.hypot(tx - x, ty - y) < 1.0


def test_many_beams_do_not_make_the_speed_oscillate():
    state = initial_platform_state(0.9)._replace(v=1.0)
    d = np.full(361, 0.4)
    psi = np.linspace(-math.pi / 2, math.pi / 2, 361)
    vs = []
    for _ in range(100):
        r = platform_step(state, 0.0, 0.0, 4.0, True, d, psi, 0.05, P)
        state = r.state
        vs.append(r.v)
    assert np.all(np.diff(vs) <= 1e-12)  # monotone deceleration, no overshoot below the limit
    assert vs[-1] == pytest.approx(P.k_obs * 0.4, abs=0.02)


def test_no_target_ramps_to_a_stop():
    state = initial_platform_state(0.9)._replace(v=0.8)
    for _ in range(30):
        r = platform_step(state, 0.0, 0.0, 0.0, False, np.empty(0), np.empty(0), 0.05, P)
        assert r.v == pytest.approx(max(0.0, state.v - P.a_max * 0.05))
        state = r.state
    assert r.v == 0.0 and r.phi_dot == 0.0


@pytest.mark.parametrize(
    "d_tar, d_obs, psi_obs",
    [(0.0, [1.0], [0.2]), (3.0, [], []), (3.0, [0.0], [0.0]), (0.0, [0.0, 0.0], [0.0, 0.0]), (1e-300, [1e-300], [3.0])],
)
def test_degenerate_inputs_stay_finite(d_tar, d_obs, psi_obs):
    state = initial_platform_state()
    for _ in range(5):
        r = platform_step(state, 0.0, 0.0, d_tar, True, np.array(d_obs), np.array(psi_obs), 0.05, P,
                          np.random.default_rng(0))
        state = r.state
        values = [r.phi_dot, r.v, r.u_left, r.u_right, r.rho, *r.w, *r.alpha, *r.gamma.ravel(), *r.f_tar, *r.f_obs]
        assert all(math.isfinite(x) for x in values)


def test_bad_input_raises():
    with pytest.raises(ShapeError):
        platform_step(initial_platform_state(), 0.0, 0.0, 1.0, True, np.ones(3), np.ones(2), 0.05, P)
    with pytest.raises(DynamicsError):
        platform_step(initial_platform_state(), float("nan"), 0.0, 1.0, True, np.ones(2), np.ones(2), 0.05, P)
    with pytest.raises(DynamicsError):
        platform_step(initial_platform_state(), 0.0, 0.0, 1.0, True, np.array([np.inf]), np.ones(1), 0.05, P)
    with pytest.raises(ParameterError):
        PlatformParams(r_limit=0.5)


def test_fusion_eq8_and_sum_eq17_by_hand():
    from shared.dynamics import CompetitionParams, PlatformState

    p = PlatformParams(competition=CompetitionParams(tau=1e9, noise_std=0.0))  # weights frozen
    d, psi = np.array([0.7, 1.2]), np.array([0.3, -0.4])
    v, phi, psi_tar, d_tar, dt = 0.4, 0.1, 0.5, 3.0, 0.05
    r = platform_step(PlatformState(v, np.array([0.6, 0.3])), phi, psi_tar, d_tar, True, d, psi, dt, p)
    f_obs_phi = sum(obstacle_heading_rates(phi, [di], [pi], p)[0] for di, pi in zip(d, psi))  # Eq. 17
    f_obs_v = sum(obstacle_speed_rates(v, [di], p)[0] for di in d)
    assert r.f_obs == pytest.approx([f_obs_phi, f_obs_v])
    assert r.phi_dot == pytest.approx(0.6 * target_heading_rate(phi, psi_tar, p) + 0.3 * f_obs_phi, rel=1e-6)  # Eq. 8
    f_v = 0.6 * target_speed_rate(v, d_tar, p, psi_tar - phi) + 0.3 * f_obs_v
    active = np.count_nonzero(obstacle_speed_rates(v, d, p))
    kappa = 0.6 * p.lambda_tar_v + 0.3 * p.lambda_obs_v * active
    assert r.v == pytest.approx(v + dt * f_v / (1 + dt * kappa), rel=1e-6)


def test_heading_attractor_fades_at_the_target():
    state = initial_platform_state(0.9)
    far = platform_step(state, 0.0, 1.5, 1.0, True, np.empty(0), np.empty(0), 0.05, P)
    near = platform_step(state, 0.0, 1.5, 0.02, True, np.empty(0), np.empty(0), 0.05, P)
    at = platform_step(state, 0.0, 1.5, 0.0, True, np.empty(0), np.empty(0), 0.05, P)
    assert near.phi_dot == pytest.approx(far.phi_dot * 0.02 / P.heading_fade_distance, rel=1e-3)
    assert at.phi_dot == 0.0
