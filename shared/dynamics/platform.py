"""Mobile platform behaviours: heading and speed dynamics (Eq. 8–21) and wheel kinematics (Eq. 9–12).

Angles are world-frame headings [rad]; ``phi`` is the platform heading, ``psi_tar`` the
direction to the target, ``psi`` (N,) the directions to the obstacles, ``d`` (N,) their
distances [m] measured from the platform's footprint (clearance, see ``obstacle_sigma``).
Obstacle terms are vectorised over the N obstacles (a 361-beam scan is 361 obstacles).

Behaviour order of the competition: ``TARGET, OBSTACLE`` = 0, 1.

Entry point for a controller: ``platform_step(state, inputs, dt, params, rng)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared import robot
from shared.dynamics.competitive import integrate_competition
from shared.dynamics.exceptions import DynamicsError, ShapeError
from shared.dynamics.params import PlatformParams
from shared.geometry import on_the_way

TARGET, OBSTACLE = 0, 1
_TWO_PI = 2.0 * math.pi
_RATIO_CAP = 1e6  # d_obs_min / d_tar beyond this saturates tanh anyway


# --- target dynamics ---------------------------------------------------------
def target_heading_rate(phi: float, psi_tar: float, p: PlatformParams) -> float:
    """Eq. 13: f_tar^phi = lambda_tar^phi sin(psi_tar - phi) [rad/s]."""
    return p.lambda_tar_phi * math.sin(psi_tar - phi)


def target_speed_rate(v: float, d_tar: float, p: PlatformParams, heading_error: float = 0.0) -> float:
    """Eq. 14: f_tar^v = lambda_tar^v (min(k_tar d_tar, v_max) - v) [m/s^2].

    Extension (``p.speed_follows_heading``): the desired speed is scaled by
    (1 + cos(psi_tar - phi)) / 2, ``heading_error`` = psi_tar - phi, so a platform facing away
    from its target turns towards it before it drives, instead of driving off at full speed
    while Eq. 13 turns it round (the base cannot reverse). Half speed at 90 degrees: a detour
    that leads across the target direction is not slowed to a crawl.
    """
    desired = min(p.k_tar * d_tar, p.v_max)
    if p.speed_follows_heading:
        desired *= 0.5 * (1.0 + math.cos(heading_error))
    return p.lambda_tar_v * (desired - v)


# --- obstacle dynamics -------------------------------------------------------
def obstacle_sigma(d, p: PlatformParams) -> np.ndarray:
    """Angular range sigma_i of Eq. 15: arcsin((R + D_s)/(R + d_i)), capped at pi/2 when d_i < D_s.

    The paper writes arcsin((1 + D_s)/(1 + d)); its "1" is the robot radius R
    (``p.sigma_radius``) when d is the clearance from the footprint. With that reading an
    obstacle point at clearance d and bearing sigma is passed at exactly D_s, so two obstacles
    form an attractor between them exactly when the gap leaves D_s on both sides.
    """
    d = np.maximum(np.asarray(d, dtype=float), 0.0)
    return np.arcsin(np.minimum((p.sigma_radius + p.safety_distance) / (p.sigma_radius + d), 1.0))


def obstacle_heading_rates(phi: float, d, psi, p: PlatformParams) -> np.ndarray:
    """Eq. 15 per obstacle, (N,) [rad/s]: lambda (phi - psi_i) e^{-c d_i} e^{-(phi - psi_i)^2 / 2 sigma_i^2}.

    phi - psi_i is wrapped to [-pi, pi); the term is positive when phi is left of psi_i, so the
    repellor pushes phi away from psi_i (Althaus's form).
    """
    d = np.asarray(d, dtype=float)
    delta = np.asarray(phi - np.asarray(psi, dtype=float))
    delta = (delta + math.pi) % _TWO_PI - math.pi
    sigma = obstacle_sigma(d, p)
    return p.lambda_obs_phi * delta * np.exp(-p.c_obs * np.maximum(d, 0.0) - delta * delta / (2.0 * sigma * sigma))


def obstacle_speed_rates(v: float, d, p: PlatformParams) -> np.ndarray:
    """Eq. 16 per obstacle, (N,) [m/s^2], with v_max,i = max(k_obs d_i, v_min)."""
    vmax_i = np.maximum(p.k_obs * np.asarray(d, dtype=float), p.v_min)
    if v < p.v_min:
        return np.full(vmax_i.shape, -p.lambda_obs_v * (v - p.v_min))
    return -p.lambda_obs_v * np.maximum(v - vmax_i, 0.0)


def obstacle_density(d, p: PlatformParams) -> float:
    """Eq. 21: rho = max_i 1/d_obs,i [1/m]; 0 without obstacles; d clamped to d_min."""
    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return 0.0
    return 1.0 / max(float(d.min()), p.d_min)


def closest_obstacle_on_the_way(d, psi, psi_tar: float, d_tar: float, p: PlatformParams) -> float:
    """d_obs,min of Eq. 18 [m]: the clearance of the closest obstacle on the way to the target.

    Eq. 18 lets the target suppress avoidance "when the ratio between the distance to the target
    and the closest object is sufficient to ensure the movement towards the target will be
    collision free". This tests that directly: an obstacle is on the way when it lies ahead
    (towards the target) and within R + D_s (``sigma_radius + safety_distance``) of the straight
    segment from the platform to the target, the footprint swept with its safety distance. A wall
    beside the path, the box behind the stand point or a person behind the platform is not on the
    way. inf when nothing is.
    d (N,) clearances from the footprint, psi (N,) world directions.
    """
    d = np.asarray(d, dtype=float)
    if d.size == 0:
        return math.inf
    rel = np.asarray(psi, dtype=float) - psi_tar
    r = p.sigma_radius + d  # from the platform origin
    way = on_the_way(r * np.cos(rel), r * np.sin(rel), d_tar, p.sigma_radius + p.safety_distance)
    return float(d[way].min()) if way.any() else math.inf


class PlatformCompetition(NamedTuple):
    """alpha (2,) and gamma (2, 2) (gamma[j, b]: j upon b), order TARGET, OBSTACLE."""

    alpha: np.ndarray
    gamma: np.ndarray


def target_obstacle_interaction(d_obs_min: float, d_tar: float, p: PlatformParams) -> float:
    """Eq. 18: gamma_tar,obs = 1/2 (1 + tanh(r_gain (d_obs_min / d_tar - r_limit)))."""
    ratio = min(d_obs_min / max(d_tar, p.d_min), _RATIO_CAP)
    return 0.5 * (1.0 + math.tanh(p.r_gain * (ratio - p.r_limit)))


def obstacle_advantage(rho: float, p: PlatformParams) -> float:
    """Eq. 19: alpha_obs = tanh((rho - rho_0) / rho_0)."""
    return math.tanh((rho - p.rho_0) / p.rho_0)


def obstacle_target_interaction(rho: float, gamma_tar_obs: float, p: PlatformParams) -> float:
    """Eq. 20: gamma_obs,tar = 1/2 (1 + tanh((rho - rho_0)/sigma_rho)) (1 - gamma_tar,obs).

    The threshold here is ``p.rho_0_suppress`` (the paper reuses rho_0 of Eq. 19): the
    obstacle behaviour comes on at rho_0, the target is suppressed only at the higher
    density rho_0_suppress, so between the two both act and their fields add (Eq. 8).
    """
    return 0.5 * (1.0 + math.tanh((rho - p.rho_0_suppress) / p.sigma_rho)) * (1.0 - gamma_tar_obs)


def platform_competition(d_tar: float, d_obs_min: float, rho: float, has_target: bool,
                         p: PlatformParams) -> PlatformCompetition:
    """Advantages and interactions of Section III-C (Eq. 18–20); alpha_tar = +-0.5."""
    g_to = target_obstacle_interaction(d_obs_min, d_tar, p)
    alpha = np.array([p.alpha_tar if has_target else -p.alpha_tar, obstacle_advantage(rho, p)])
    gamma = np.array([[0.0, g_to], [obstacle_target_interaction(rho, g_to, p), 0.0]])
    return PlatformCompetition(alpha, gamma)


# --- wheels -------------------------------------------------------------------
def wheel_speeds(phi_dot: float, v: float) -> tuple[float, float]:
    """Eq. 9–12: (u_left, u_right) [wheel rev/s] from yaw rate [rad/s] and speed [m/s]."""
    forward = v / (math.pi * robot.WHEEL_DIAMETER)
    delta = phi_dot * robot.WHEELBASE / (robot.WHEEL_DIAMETER * math.pi)  # Eq. 12
    return forward - 0.5 * delta, forward + 0.5 * delta


def body_velocity(u_left: float, u_right: float) -> tuple[float, float]:
    """Inverse of Eq. 9–12: (phi_dot [rad/s], v [m/s]) from wheel speeds [rev/s]."""
    v = 0.5 * (u_left + u_right) * math.pi * robot.WHEEL_DIAMETER
    phi_dot = (u_right - u_left) * robot.WHEEL_DIAMETER * math.pi / robot.WHEELBASE
    return phi_dot, v


# --- one control tick ----------------------------------------------------------
class PlatformState(NamedTuple):
    """What the platform dynamics carry between ticks: v [m/s], w (2,) = (w_tar, w_obs)."""

    v: float
    w: np.ndarray


def initial_platform_state(w0: float = 0.1) -> PlatformState:
    """Standing still, both weights slightly on so Eq. 3 can select one (w = 0 is a fixed point)."""
    return PlatformState(0.0, np.array([w0, w0]))


class PlatformResult(NamedTuple):
    """One tick of the platform dynamics.

    state: the new PlatformState; phi_dot [rad/s] and v [m/s] the commanded motion;
    u_left, u_right [rev/s] (Eq. 9–10, before the top-level w_mobile of Eq. 1);
    w (2,), alpha (2,), gamma (2, 2) of the competition; rho [1/m] (Eq. 21);
    f_tar (2,), f_obs (2,) = (phi, v) rates of Eq. 13–14 and Eq. 17.
    """

    state: PlatformState
    phi_dot: float
    v: float
    u_left: float
    u_right: float
    w: np.ndarray
    alpha: np.ndarray
    gamma: np.ndarray
    rho: float
    f_tar: np.ndarray
    f_obs: np.ndarray


def platform_step(state: PlatformState, phi: float, psi_tar: float, d_tar: float, has_target: bool,
                  d_obs, psi_obs, dt: float, p: PlatformParams,
                  rng: np.random.Generator | None = None) -> PlatformResult:
    """One control tick: competition (Eq. 3, 18–21), fusion (Eq. 8), speed integration, wheels (Eq. 9–12).

    The fused speed rate (Eq. 8) is integrated linearly implicitly,
    v+ = v + dt f / (1 + dt kappa) with kappa = -df/dv, because Eq. 17 sums one term per
    obstacle and explicit Euler would oscillate with hundreds of them. v is kept in
    [0, v_max], its change within a_max dt, and phi_dot within +-yaw_rate_max.

    Raises:
        ShapeError: d_obs and psi_obs differ in shape or are not 1-D.
        DynamicsError: a non-finite input or dt <= 0.
    """
    d_obs = np.asarray(d_obs, dtype=float)
    psi_obs = np.asarray(psi_obs, dtype=float)
    if d_obs.ndim != 1 or psi_obs.shape != d_obs.shape:
        raise ShapeError(f"d_obs and psi_obs must both be (N,), got {d_obs.shape} and {psi_obs.shape}")
    scalars = (state.v, phi, psi_tar, d_tar, dt)
    if not all(math.isfinite(x) for x in scalars) or not dt > 0.0:
        raise DynamicsError(f"platform_step needs finite v, phi, psi_tar, d_tar and dt > 0, got {scalars}")
    if not (np.isfinite(d_obs).all() and np.isfinite(psi_obs).all()):
        raise DynamicsError("obstacle distances and directions must be finite")
    d_tar = max(d_tar, 0.0)
    v = state.v
    d_clamped = np.maximum(d_obs, p.d_min)
    n_obs = d_obs.shape[0]
    d_obs_min = float(d_clamped.min()) if n_obs else math.inf

    rho = 1.0 / d_obs_min if n_obs else 0.0  # Eq. 21
    if p.eq18_on_the_way:
        d_obs_min = max(closest_obstacle_on_the_way(d_clamped, psi_obs, psi_tar, d_tar, p), p.d_min)
    comp = platform_competition(d_tar, d_obs_min, rho, has_target, p)
    cp = p.competition
    w = integrate_competition(state.w, comp.alpha, comp.gamma, cp.tau, dt, max_substep=cp.max_substep,
                              noise_std=cp.noise_std, rng=rng, w_floor=cp.w_floor)
    w_tar, w_obs = abs(float(w[0])), abs(float(w[1]))

    if not has_target:
        # Nothing to go to: the weights keep evolving, the motion ramps to a stop (a_max).
        v_new = max(0.0, v - p.a_max * dt)
        u_left, u_right = wheel_speeds(0.0, v_new)
        zero = np.zeros(2)
        return PlatformResult(PlatformState(v_new, w), 0.0, v_new, u_left, u_right, w, comp.alpha, comp.gamma,
                              rho, zero, zero.copy())
    f_tar_phi = target_heading_rate(phi, psi_tar, p)
    if d_tar < p.heading_fade_distance:
        f_tar_phi *= d_tar / p.heading_fade_distance  # psi_tar is meaningless at the target
    f_tar_v = target_speed_rate(v, d_tar, p, psi_tar - phi)
    kappa = w_tar * p.lambda_tar_v
    if n_obs:
        f_obs_phi = float(obstacle_heading_rates(phi, d_clamped, psi_obs, p).sum())
        speed_terms = obstacle_speed_rates(v, d_clamped, p)
        f_obs_v = float(speed_terms.sum())
        kappa += w_obs * p.lambda_obs_v * float(np.count_nonzero(speed_terms))
    else:
        f_obs_phi = f_obs_v = 0.0

    phi_dot = w_tar * f_tar_phi + w_obs * f_obs_phi  # Eq. 8, heading
    phi_dot = min(p.yaw_rate_max, max(-p.yaw_rate_max, phi_dot))
    f_v = w_tar * f_tar_v + w_obs * f_obs_v  # Eq. 8, speed
    dv = dt * f_v / (1.0 + dt * kappa)
    dv = min(p.a_max * dt, max(-p.a_max * dt, dv))
    v_new = min(p.v_max, max(0.0, v + dv))

    u_left, u_right = wheel_speeds(phi_dot, v_new)
    return PlatformResult(PlatformState(v_new, w), phi_dot, v_new, u_left, u_right, w, comp.alpha, comp.gamma,
                          rho, np.array([f_tar_phi, f_tar_v]), np.array([f_obs_phi, f_obs_v]))
