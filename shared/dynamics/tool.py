"""Tool (end-effector) behaviours of the manipulator, Eq. 22–32.

Conventions:

* velocity screws ``nu`` are (6,) = (vx, vy, vz, wx, wy, wz) in the arm base frame [m/s, rad/s];
* ``T_cur``, ``T_des`` are 4x4 tool poses in that same frame;
* obstacles are ``n`` (N, 3): the vector from obstacle i's closest point **to the tool**
  (|n_i| is the distance). With this direction Eq. 26–27 turn v *towards* n_i, i.e. away from
  the obstacle — a repellor. (Pointing n_i at the obstacle would make Eq. 27 an attractor.)

Behaviour order of the competition: ``TARGET, OBSTACLE`` = 0, 1.

Entry point for a controller: ``tool_step(nu_cur, w, T_cur, T_des, has_target, n, dt, params, rng)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.dynamics.competitive import integrate_competition
from shared.dynamics.exceptions import DynamicsError, ShapeError
from shared.dynamics.params import ToolParams
from shared.geometry import on_the_way, pose_error

TARGET, OBSTACLE = 0, 1
_EPS = 1e-9
_RATIO_CAP = 1e6


def target_screw(T_cur: np.ndarray, T_des: np.ndarray, p: ToolParams) -> np.ndarray:
    """nu_tar (6,) of Section IV-A: k_pose * pose_error(T_cur, T_des), scaled by one common factor
    so that |linear| <= nu_max and |angular| <= omega_max (the screw keeps its direction)."""
    nu = p.k_pose * pose_error(np.asarray(T_cur, dtype=float), np.asarray(T_des, dtype=float))
    n0, n1, n2, n3, n4, n5 = nu.tolist()
    lin = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    ang = math.sqrt(n3 * n3 + n4 * n4 + n5 * n5)
    scale = min(1.0, p.nu_max / lin if lin > _EPS else 1.0, p.omega_max / ang if ang > _EPS else 1.0)
    return nu * scale


def target_rate(nu_cur, nu_tar, p: ToolParams) -> np.ndarray:
    """Eq. 23: f_tar = -lambda_tar (nu_cur - nu_tar), (6,)."""
    return -p.lambda_tar * (np.asarray(nu_cur, dtype=float) - np.asarray(nu_tar, dtype=float))


def _cross_rows(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """v x n_i for every row of n (N, 3); faster than np.cross for small N."""
    c = np.empty_like(n)
    c[:, 0] = v[1] * n[:, 2] - v[2] * n[:, 1]
    c[:, 1] = v[2] * n[:, 0] - v[0] * n[:, 2]
    c[:, 2] = v[0] * n[:, 1] - v[1] * n[:, 0]
    return c


def obstacle_angles(v, n) -> np.ndarray:
    """Eq. 24: theta_i = arcsin(|v x n_i| / (|v| |n_i|)), (N,) in [0, pi/2]; 0 when v = 0 or n_i = 0."""
    v = np.asarray(v, dtype=float)
    n = np.asarray(n, dtype=float).reshape(-1, 3)
    c = _cross_rows(v, n)
    denom = math.sqrt(float(v @ v)) * np.sqrt(np.einsum("ij,ij->i", n, n))
    ratio = np.where(denom > _EPS, np.sqrt(np.einsum("ij,ij->i", c, c)) / np.maximum(denom, _EPS), 0.0)
    return np.arcsin(np.minimum(ratio, 1.0))


def obstacle_turn_rates(theta, dist, p: ToolParams) -> np.ndarray:
    """Eq. 25: theta_dot_i = lambda |pi/2 - theta_i| e^{-c |n_i|} e^{-theta_i^2 / 2 sigma_theta^2}, (N,)."""
    theta = np.asarray(theta, dtype=float)
    # theta from Eq. 24 lies in [0, pi/2], so |pi/2 - theta| = pi/2 - theta there; abs kept for any input
    return p.lambda_obs_theta * np.abs(0.5 * math.pi - theta) * np.exp(
        -p.c_obs * np.asarray(dist, dtype=float) - (0.5 / p.sigma_theta**2) * (theta * theta))


def _direction_rate(v: np.ndarray, v_norm: float, n: np.ndarray, dist: np.ndarray, p: ToolParams) -> np.ndarray:
    """Eq. 24-27 with |v| and |n_i| already known (shared by obstacle_direction_rate and tool_step).

    Divisions use a 1e-300 guard instead of masks: where a denominator is 0 the numerator
    (|v x n_i| or v x n_i) is 0 too, so the term is exactly 0 — never NaN.
    """
    vx, vy, vz = v.tolist()
    c = n @ np.array([[0.0, vz, -vy], [-vz, 0.0, vx], [vy, -vx, 0.0]])  # rows v x n_i
    c_norm = np.sqrt(np.einsum("ij,ij->i", c, c))
    theta = np.arcsin(np.minimum(c_norm / (v_norm * dist + 1e-300), 1.0))  # Eq. 24
    rate = obstacle_turn_rates(theta, dist, p)  # Eq. 25
    ox, oy, oz = ((rate / (c_norm + 1e-300)) @ c).tolist()  # Eq. 26 summed over i
    return np.array([oy * vz - oz * vy, oz * vx - ox * vz, ox * vy - oy * vx])  # Eq. 27


def obstacle_direction_rate(v, n, p: ToolParams) -> np.ndarray:
    """Eq. 26–27: f_obs,dir = (sum_i theta_dot_i (v x n_i)/|v x n_i|) x v, (3,).

    An obstacle with v parallel to n_i (no defined turning axis) or v = 0 contributes 0.
    """
    v = np.asarray(v, dtype=float)
    n = np.asarray(n, dtype=float).reshape(-1, 3)
    if n.shape[0] == 0:
        return np.zeros(3)
    return _direction_rate(v, math.sqrt(float(v @ v)), n, np.sqrt(np.einsum("ij,ij->i", n, n)), p)


def obstacle_speed_terms(speed: float, dist, p: ToolParams) -> np.ndarray:
    """Eq. 28 per obstacle, (N,) [m/s^2], with v_max,i = max(k_obs |n_i|, v_min)."""
    vmax_i = np.maximum(p.k_obs * np.asarray(dist, dtype=float), p.v_min)
    if speed < p.v_min:
        return np.full(vmax_i.shape, -p.lambda_obs_v * (speed - p.v_min))
    return -p.lambda_obs_v * np.maximum(speed - vmax_i, 0.0)


def obstacle_speed_rate(v, n, p: ToolParams) -> np.ndarray:
    """Eq. 29: f_obs,vel = sum_i f_i v/|v|, (3,); 0 at v = 0 (no direction to speed up in)."""
    v = np.asarray(v, dtype=float)
    n = np.asarray(n, dtype=float).reshape(-1, 3)
    speed = math.sqrt(float(v @ v))
    if n.shape[0] == 0 or speed < _EPS:
        return np.zeros(3)
    total = float(obstacle_speed_terms(speed, np.sqrt(np.einsum("ij,ij->i", n, n)), p).sum())
    return v * (total / speed)


def tool_density(dist, p: ToolParams) -> float:
    """Eq. 21 on tool distances: rho = max_i 1/|n_i| [1/m]; 0 without obstacles."""
    dist = np.asarray(dist, dtype=float)
    return 1.0 / max(float(dist.min()), p.d_min) if dist.size else 0.0


class ToolCompetition(NamedTuple):
    """alpha (2,), gamma (2, 2) (gamma[j, b]: j upon b), order TARGET, OBSTACLE."""

    alpha: np.ndarray
    gamma: np.ndarray


def closest_tool_obstacle_on_the_way(n: np.ndarray, dist: np.ndarray, to_target: np.ndarray,
                                     p: ToolParams) -> float:
    """The dist_min of Eq. 30 [m]: the closest obstacle on the tool's way to its target.

    As for the platform (``platform.closest_obstacle_on_the_way``): Eq. 30 asks whether the
    motion to the target is collision free, so only obstacle points ahead of the tool and within
    ``path_radius`` of the straight segment to the target count. The table top under a place pose
    is not on the way; a sphere between tool and target is. n (N, 3) obstacle-to-tool vectors
    (the module's convention), dist (N,) their lengths, to_target (3,) target minus tool
    position. inf when nothing is.
    """
    d_tar = math.sqrt(float(to_target @ to_target))
    if dist.size == 0 or d_tar < p.d_min:
        return math.inf
    u = to_target / d_tar
    along = -(n @ u)  # the obstacle point is at -n from the tool
    lateral = np.sqrt(np.maximum(dist * dist - along * along, 0.0))
    way = on_the_way(along, lateral, d_tar, p.path_radius)
    return float(dist[way].min()) if way.any() else math.inf


def tool_competition(d_tar: float, dist_min: float, rho: float, has_target: bool, p: ToolParams) -> ToolCompetition:
    """Section IV-C: alpha_tar = +-0.5, gamma_tar,obs (Eq. 30), alpha_obs (Eq. 31), gamma_obs,tar (Eq. 32)."""
    ratio = dist_min / max(d_tar, p.d_min)
    ratio = _RATIO_CAP if math.isnan(ratio) else min(ratio, _RATIO_CAP)  # inf/inf: no target, no obstacle
    g_to = 0.5 * (1.0 + math.tanh(p.r_gain * (ratio - p.r_limit)))  # Eq. 30
    a_obs = math.tanh((rho - p.rho_0) / p.rho_0)  # Eq. 31
    g_ot = 0.5 * (1.0 + math.tanh((rho - p.rho_0) / p.sigma_rho)) * (1.0 - g_to)  # Eq. 32
    alpha = np.array([p.alpha_tar if has_target else -p.alpha_tar, a_obs])
    return ToolCompetition(alpha, np.array([[0.0, g_to], [g_ot, 0.0]]))


class ToolResult(NamedTuple):
    """One tick of the tool behaviours.

    nu_des (6,): desired tool screw (Eq. 22) for the IK; w (2,), alpha (2,), gamma (2, 2);
    rho [1/m]; d_tar [m] tool-to-target distance; f_tar (6,), f_dir (3,), f_vel (3,).
    """

    nu_des: np.ndarray
    w: np.ndarray
    alpha: np.ndarray
    gamma: np.ndarray
    rho: float
    d_tar: float
    f_tar: np.ndarray
    f_dir: np.ndarray
    f_vel: np.ndarray


def tool_step(nu_cur, w, T_cur, T_des, has_target: bool, n, dt: float, p: ToolParams,
              rng: np.random.Generator | None = None) -> ToolResult:
    """One control tick: competition (Eq. 3, 30–32), behaviours (Eq. 23–29), integration (Eq. 22).

    Eq. 22 is integrated linearly implicitly, nu_des = nu_cur + dt F / (1 + dt kappa),
    kappa = w_tar lambda_tar + w_obs lambda_obs_v (number of active speed terms), which equals
    Eq. 22 as dt -> 0 and cannot overshoot when many obstacles add up. Without a target the
    target term brings nu to 0 (nu_tar = 0) at full strength, whatever w_tar.

    Raises:
        ShapeError: nu_cur not (6,), w not (2,), T not 4x4 or n not (N, 3).
        DynamicsError: non-finite input or dt <= 0.
    """
    nu_cur = np.asarray(nu_cur, dtype=float)
    T_cur = np.asarray(T_cur, dtype=float)
    T_des = np.asarray(T_des, dtype=float)
    n = np.asarray(n, dtype=float)
    if n.size == 0:
        n = n.reshape(0, 3)
    if nu_cur.shape != (6,) or np.shape(w) != (2,) or T_cur.shape != (4, 4) or T_des.shape != (4, 4) \
            or n.ndim != 2 or n.shape[1] != 3:
        raise ShapeError(f"tool_step expects nu (6,), w (2,), T (4, 4), n (N, 3); got {nu_cur.shape}, "
                         f"{np.shape(w)}, {T_cur.shape}, {T_des.shape}, {n.shape}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise DynamicsError(f"dt must be finite and > 0, got {dt}")
    if not (math.isfinite(float(nu_cur.sum()) + float(T_cur.sum()) + float(T_des.sum()) + float(n.sum()))):
        raise DynamicsError("tool_step inputs must be finite")

    if has_target:
        nu_tar = target_screw(T_cur, T_des, p)
        dp = T_des[:3, 3] - T_cur[:3, 3]
        d_tar = math.sqrt(float(dp @ dp))
    else:
        nu_tar = np.zeros(6)
        d_tar = math.inf
    dist = np.sqrt(np.einsum("ij,ij->i", n, n))
    dist_min = max(float(dist.min()), p.d_min) if dist.size else math.inf
    rho = 1.0 / dist_min if dist.size else 0.0  # Eq. 21 with tool distances
    if p.eq30_on_the_way and has_target:
        dist_min = max(closest_tool_obstacle_on_the_way(n, dist, dp, p), p.d_min)
    comp = tool_competition(d_tar, dist_min, rho, has_target, p)
    cp = p.competition
    w_new = integrate_competition(w, comp.alpha, comp.gamma, cp.tau, dt, max_substep=cp.max_substep,
                                  noise_std=cp.noise_std, rng=rng, w_floor=cp.w_floor)
    w_tar, w_obs = abs(float(w_new[0])), abs(float(w_new[1]))

    f_tar = target_rate(nu_cur, nu_tar, p)
    v = nu_cur[:3]
    speed = math.sqrt(float(v @ v))
    f_dir = _direction_rate(v, speed, n, dist, p) if dist.size else np.zeros(3)
    if dist.size and speed >= _EPS:
        terms = obstacle_speed_terms(speed, dist, p)
        f_vel = v * (float(terms.sum()) / speed)
        active = float(np.count_nonzero(terms))
    else:
        f_vel = np.zeros(3)
        active = 0.0
    if not has_target:
        w_tar = 1.0  # the "target" is rest (nu_tar = 0) and must act whatever its weight
    F = w_tar * f_tar
    F[:3] += w_obs * (f_dir + f_vel)
    kappa = w_tar * p.lambda_tar + w_obs * p.lambda_obs_v * active
    nu_des = nu_cur + (dt / (1.0 + dt * kappa)) * F
    return ToolResult(nu_des, w_new, comp.alpha, comp.gamma, rho, d_tar, f_tar, f_dir, f_vel)
