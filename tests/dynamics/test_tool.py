"""Eq. 22-32: tool target and obstacle behaviours, competition, integration."""

import math

import numpy as np
import pytest

from shared.dynamics import ToolParams, tool_step
from shared.dynamics.exceptions import DynamicsError, ShapeError
from shared.dynamics.tool import (
    closest_tool_obstacle_on_the_way,
    obstacle_angles,
    obstacle_direction_rate,
    obstacle_speed_rate,
    obstacle_speed_terms,
    obstacle_turn_rates,
    target_rate,
    target_screw,
    tool_competition,
)
from shared.geometry import rot_z, rotation_exp, transform

P = ToolParams()


def test_target_screw_scaled_to_limits():
    T_des = transform(p=[0.3, 0.0, 0.1])
    nu = target_screw(np.eye(4), T_des, P)
    raw = P.k_pose * np.array([0.3, 0.0, 0.1])
    assert nu[:3] == pytest.approx(raw * P.nu_max / np.linalg.norm(raw)) and np.all(nu[3:] == 0)
    # rotation only: limited by omega_max, direction kept
    nu = target_screw(np.eye(4), transform(R=rot_z(2.0)), P)
    assert nu == pytest.approx([0, 0, 0, 0, 0, P.omega_max])
    # small error: unscaled
    nu = target_screw(np.eye(4), transform(p=[0.01, 0.0, 0.0]), P)
    assert nu == pytest.approx([P.k_pose * 0.01, 0, 0, 0, 0, 0])


def test_target_rate_eq23():
    assert target_rate(np.ones(6), np.zeros(6), P) == pytest.approx(np.full(6, -P.lambda_tar))


def test_angle_eq24_and_turn_rate_eq25_by_hand():
    theta = obstacle_angles([1.0, 0.0, 0.0], [[1.0, 1.0, 0.0], [0.0, 2.0, 0.0], [3.0, 0.0, 0.0]])
    assert theta == pytest.approx([math.pi / 4, math.pi / 2, 0.0])
    rate = obstacle_turn_rates([math.pi / 4], [0.1], P)[0]
    expected = P.lambda_obs_theta * (math.pi / 4) * math.exp(-P.c_obs * 0.1) * math.exp(-(math.pi / 4) ** 2 / (2 * P.sigma_theta**2))
    assert rate == pytest.approx(expected)


def test_direction_eq26_27_turns_away_from_the_obstacle():
    v = np.array([0.2, 0.0, 0.0])
    a = 0.1 / math.sqrt(2)
    n = np.array([[-a, a, 0.0]])  # obstacle ahead on the -y side; n points from it to the tool
    theta_dot = obstacle_turn_rates(obstacle_angles(v, n), [0.1], P)[0]
    f = obstacle_direction_rate(v, n, p=P)
    assert f == pytest.approx([0.0, theta_dot * 0.2, 0.0])  # omega = theta_dot z, z x v = +y
    assert f @ v == pytest.approx(0.0)  # a pure turn


def test_speed_eq28_29_by_hand():
    v = np.array([0.0, 0.3, 0.0])
    n = np.array([[0.1, 0.0, 0.0], [0.5, 0.0, 0.0]])  # v_max,i = 0.1, 0.5
    terms = obstacle_speed_terms(0.3, [0.1, 0.5], P)
    assert terms == pytest.approx([-P.lambda_obs_v * 0.2, 0.0])
    assert obstacle_speed_rate(v, n, P) == pytest.approx([0.0, -P.lambda_obs_v * 0.2, 0.0])
    assert obstacle_speed_terms(0.0, [0.1], P) == pytest.approx([P.lambda_obs_v * P.v_min])


def test_competition_eq30_32_by_hand():
    comp = tool_competition(0.2, 0.1, 10.0, True, P)
    g_to = 0.5 * (1 + math.tanh(P.r_gain * (0.5 - P.r_limit)))
    assert comp.gamma[0, 1] == pytest.approx(g_to)
    assert comp.alpha == pytest.approx([P.alpha_tar, math.tanh((10.0 - P.rho_0) / P.rho_0)])
    assert comp.gamma[1, 0] == pytest.approx(0.5 * (1 + math.tanh((10.0 - P.rho_0) / P.sigma_rho)) * (1 - g_to))


def _drive(T, T_des, n_fn, steps=400, dt=0.05):
    nu, w = np.zeros(6), np.array([0.1, 0.1])
    speeds, clear = [], []
    for _ in range(steps):
        n = n_fn(T)
        r = tool_step(nu, w, T, T_des, True, n, dt, P)
        nu, w = r.nu_des, r.w
        T = T.copy()
        T[:3, 3] += dt * nu[:3]
        T[:3, :3] = rotation_exp(dt * nu[3:]) @ T[:3, :3]
        speeds.append(np.linalg.norm(nu[:3]))
        if len(n):
            clear.append(np.linalg.norm(n, axis=1).min())
    return T, np.array(speeds), clear


def test_reaches_the_target_pose_in_free_space():
    T_des = transform(R=rot_z(0.5), p=[0.4, -0.2, 0.3])
    T, speeds, _ = _drive(np.eye(4), T_des, lambda T: np.empty((0, 3)))
    assert np.linalg.norm(T[:3, 3] - T_des[:3, 3]) < 1e-3
    assert np.allclose(T[:3, :3], T_des[:3, :3], atol=1e-3)
    assert speeds.max() <= P.nu_max * 1.001


def test_tool_obstacles_on_the_way_by_hand():
    # Tool at the origin, target 0.3 m along +x; obstacle points given where they are, n = -point.
    r = P.path_radius
    to_target = np.array([0.3, 0.0, 0.0])
    cases = [
        ([0.15, 0.0, -(r - 0.005)], True),   # just inside the band below the path
        ([0.15, 0.0, -(r + 0.005)], False),  # a surface under the place pose, just outside it
        ([0.33, 0.0, 0.0], True),            # beyond the target, within the band around its end
        ([0.37, 0.0, 0.0], False),
        ([-0.03, 0.0, 0.0], False),          # behind the tool
    ]
    for point, on in cases:
        n = -np.array([point])
        dist = np.linalg.norm(n, axis=1)
        got = closest_tool_obstacle_on_the_way(n, dist, to_target, P)
        assert (got == pytest.approx(dist[0])) if on else got == math.inf, point


def test_a_surface_under_the_place_pose_does_not_suppress_the_target():
    # Placing: the tool moves 10 cm sideways to a pose 7.5 cm above a surface. With Eq. 30 on the
    # way the target stays in charge (the surface is not in the way); with the paper's nearest
    # obstacle anywhere the obstacle behaviour takes over (rho = 13 > rho_0 = 4).
    T_des = transform(p=[0.1, 0.0, 0.0])
    n = np.array([[0.0, 0.0, 0.075]])  # the surface point straight below, n from it to the tool
    literal = ToolParams(eq30_on_the_way=False)
    for params, target_wins in ((P, True), (literal, False)):
        w = np.array([0.9, 0.1])
        for _ in range(60):
            r = tool_step(np.zeros(6), w, np.eye(4), T_des, True, n, 0.05, params, np.random.default_rng(0))
            w = r.w
        assert (abs(w[0]) > 0.9) if target_wins else (abs(w[0]) < 0.1), params


def test_goes_around_a_point_obstacle_on_the_straight_line():
    obstacle = np.array([0.25, 0.01, 0.0])
    T_des = transform(p=[0.5, 0.0, 0.0])
    T, _, clear = _drive(np.eye(4), T_des, lambda T: (T[:3, 3] - obstacle)[None, :], steps=600)
    assert min(clear) > 0.04  # never touches it
    assert np.linalg.norm(T[:3, 3] - T_des[:3, 3]) < 0.02


@pytest.mark.parametrize(
    "nu, T_des, n",
    [
        (np.zeros(6), np.eye(4), np.array([[0.1, 0.0, 0.0]])),  # at rest, d_tar = 0
        (np.zeros(6), transform(p=[0.2, 0, 0]), np.empty((0, 3))),  # no obstacles
        (np.array([0.1, 0, 0, 0, 0, 0]), transform(p=[0.2, 0, 0]), np.zeros((1, 3))),  # obstacle at distance 0
        (np.array([0.1, 0, 0, 0, 0, 0]), transform(p=[0.2, 0, 0]), np.array([[-0.05, 0, 0]])),  # v antiparallel n
        (np.array([0.1, 0, 0, 0, 0, 0]), transform(p=[0.2, 0, 0]), np.array([[0.05, 0, 0]])),  # v parallel n
    ],
)
def test_degenerate_cases_are_finite(nu, T_des, n):
    r = tool_step(nu, np.array([0.5, 0.5]), np.eye(4), T_des, True, n, 0.05, P, np.random.default_rng(1))
    for x in (r.nu_des, r.w, r.alpha, r.gamma, r.f_tar, r.f_dir, r.f_vel, [r.rho, r.d_tar]):
        assert np.isfinite(x).all()
    assert np.isfinite(obstacle_angles(nu[:3], n)).all()
    assert np.isfinite(obstacle_direction_rate(nu[:3], n, P)).all()
    assert np.isfinite(obstacle_speed_rate(nu[:3], n, P)).all()


def test_no_target_brings_the_tool_to_rest():
    nu, w = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.2]), np.array([0.9, 0.1])
    for _ in range(200):
        r = tool_step(nu, w, np.eye(4), np.eye(4), False, np.empty((0, 3)), 0.05, P)
        nu, w = r.nu_des, r.w
    assert np.abs(nu).max() < 1e-3


def test_bad_input_raises():
    with pytest.raises(ShapeError):
        tool_step(np.zeros(5), np.zeros(2), np.eye(4), np.eye(4), True, np.empty((0, 3)), 0.05, P)
    with pytest.raises(DynamicsError):
        tool_step(np.full(6, np.nan), np.zeros(2), np.eye(4), np.eye(4), True, np.empty((0, 3)), 0.05, P)


def test_integration_eq22_by_hand():
    from shared.dynamics import CompetitionParams

    p = ToolParams(competition=CompetitionParams(tau=1e9, noise_std=0.0))  # weights frozen
    nu = np.array([0.1, 0.05, 0.0, 0.0, 0.0, 0.1])
    n = np.array([[-0.05, 0.02, 0.01], [0.0, -0.08, 0.03]])
    T_des = transform(R=rot_z(0.3), p=[0.3, 0.1, 0.0])
    r = tool_step(nu, np.array([0.7, 0.4]), np.eye(4), T_des, True, n, 0.05, p)
    f_tar = target_rate(nu, target_screw(np.eye(4), T_des, p), p)
    f_dir = obstacle_direction_rate(nu[:3], n, p)
    f_vel = obstacle_speed_rate(nu[:3], n, p)
    F = 0.7 * f_tar
    F[:3] += 0.4 * (f_dir + f_vel)
    active = np.count_nonzero(obstacle_speed_terms(np.linalg.norm(nu[:3]), np.linalg.norm(n, axis=1), p))
    kappa = 0.7 * p.lambda_tar + 0.4 * p.lambda_obs_v * active
    assert r.nu_des == pytest.approx(nu + 0.05 * F / (1 + 0.05 * kappa), rel=1e-6)
    assert r.f_dir == pytest.approx(f_dir) and r.f_vel == pytest.approx(f_vel)
