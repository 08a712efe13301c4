"""Typed parameter sets with defaults, one per level (frozen dataclasses).

The paper gives no numbers; the defaults here are chosen for a 20 Hz loop on
the robot described in ``shared/robot.py`` and are explained, symbol by symbol,
in ``docs/parameters.md``. Units: m, rad, s.

* ``CompetitionParams`` — Eq. 3 time constant and noise, shared by every level.
* ``TopLevelParams`` — Eq. 4–7 (Mobile / Manipulator Acquisition / Retract).
* ``PlatformParams`` — Eq. 8–21 (heading and speed behaviours of the base).
* ``ToolParams`` — Eq. 22–33 (tool target/obstacle behaviours and retract).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from shared import robot
from shared.dynamics.exceptions import ParameterError


@dataclass(frozen=True)
class CompetitionParams:
    """Eq. 3: tau_b [s] transition time constant, noise_std [1/sqrt(s)] of the Wiener noise."""

    tau: float = 0.2
    noise_std: float = 0.01
    # Largest sub-step [s]; the coupled system is split per behaviour (see competitive.py).
    max_substep: float = 0.05
    # Lowest |w| kept (0 = the paper's Eq. 3); see integrate_competition.
    w_floor: float = 0.0

    def __post_init__(self):
        if not (self.tau > 0.0 and self.max_substep > 0.0 and self.noise_std >= 0.0 and 0.0 <= self.w_floor < 1.0):
            raise ParameterError(f"CompetitionParams needs tau > 0, max_substep > 0, noise_std >= 0, got {self}")


@dataclass(frozen=True)
class TopLevelParams:
    """Eq. 4–7 of the upper level."""

    k_alpha_mobile: float = 8.0  # 1/m, Eq. 4 steepness (tuned in the mission: a sharp stop at the stand point)
    d_threshold_mobile: float = 0.10  # m, Eq. 4: platform stops within this of its target (mission-tuned)
    k_alpha_manip: float = 4.0  # 1/m, Eq. 5-6 steepness
    d_threshold_manip: float = 0.6  # m, Eq. 5-6: arm acquires within this (must exceed mobile's)
    k_gamma_retract: float = 10.0  # 1/rad, Eq. 7 steepness
    epsilon_q: float = 0.15  # rad, Eq. 7: |q - q_home| counted as "home"
    # Eq. 7 saturates at 1 and Eq. 6 at 1 too, so gamma = alpha at the limit and mobile would only
    # decay algebraically; scaling Eq. 7 by 2 makes gamma > alpha (Large et al.) when the arm is out.
    # 1.0 gives the paper's literal form.
    gamma_retract_scale: float = 2.0
    competition: CompetitionParams = field(default_factory=lambda: CompetitionParams(tau=0.3))

    def __post_init__(self):
        if self.d_threshold_manip <= self.d_threshold_mobile:
            raise ParameterError(
                "d_threshold_manip must be greater than d_threshold_mobile (paper, Eq. 5), "
                f"got {self.d_threshold_manip} <= {self.d_threshold_mobile}"
            )


@dataclass(frozen=True)
class PlatformParams:
    """Eq. 8–21 of the mobile platform."""

    lambda_tar_phi: float = 1.5  # 1/s, Eq. 13 heading attractor strength
    lambda_tar_v: float = 1.0  # 1/s, Eq. 14 speed attractor strength
    k_tar: float = 0.25  # 1/s, Eq. 14: desired speed per metre to the target (lambda_tar_v >= 4 k_tar: no overshoot)
    v_max: float = robot.V_MAX  # m/s, Eq. 14
    # Extension of Eq. 14: desired speed times (1 + cos(psi_tar - phi)) / 2; see target_speed_rate.
    speed_follows_heading: bool = True
    lambda_obs_phi: float = 2.5  # 1/s, Eq. 15 repellor strength per obstacle (tuned in the closed loop)
    c_obs: float = 1.5  # 1/m, Eq. 15 decay with distance
    safety_distance: float = 0.20  # m, D_s of sigma_i (Eq. 15), clearance beyond the footprint (mission-tuned)
    # "1" in sigma_i = arcsin((1 + D_s)/(1 + d)) is the robot radius when d is measured from the
    # footprint (then the gap condition is exact, see platform.obstacle_sigma).
    sigma_radius: float = robot.FOOTPRINT_RADIUS  # m
    lambda_obs_v: float = 1.0  # 1/s, Eq. 16 per obstacle
    v_min: float = 0.05  # m/s, Eq. 16: keep creeping so the heading can still turn
    k_obs: float = 0.35  # 1/s, Eq. 16: v_max,i = k_obs * d_obs,i (tuned in the closed loop)
    alpha_tar: float = 0.5  # Section III-C: +alpha_tar with a target, -alpha_tar without
    r_gain: float = 5.0  # Eq. 18 gain (mission-tuned)
    r_limit: float = 1.0  # Eq. 18, >= 1: the target wins once the way to it is shorter than the nearest obstacle
    # Eq. 18's d_obs,min: True (extension) counts only obstacles on the way to the target (within
    # sigma_radius + D_s of the straight path, platform.closest_obstacle_on_the_way); False: the
    # nearest obstacle anywhere, as the paper writes it. See docs/parameters.md.
    eq18_on_the_way: bool = True
    rho_0: float = 1.0 / 1.5  # 1/m, Eq. 19: obstacles closer than 1.5 m give avoidance a positive advantage
    # Eq. 20 suppresses the target only when obstacles are closer than 0.8 m (the paper uses rho_0
    # here too; see docs/parameters.md for why the two thresholds are separate).
    rho_0_suppress: float = 1.0 / 0.8  # 1/m, Eq. 20
    sigma_rho: float = 0.3  # 1/m, Eq. 20
    d_min: float = 1e-3  # m, distances are clamped to this so 1/d (Eq. 21) stays finite
    # Extension: within this of the target Eq. 13 is faded linearly to 0, so pose noise around
    # the target (where psi_tar swings wildly) does not spin the platform on the spot.
    heading_fade_distance: float = 0.1  # m
    yaw_rate_max: float = robot.YAW_RATE_MAX  # rad/s, hard limit on phi_dot
    a_max: float = robot.A_MAX  # m/s^2, hard limit on |dv/dt|
    competition: CompetitionParams = field(default_factory=lambda: CompetitionParams(tau=0.1, w_floor=0.02))

    def __post_init__(self):
        if self.r_limit < 1.0:
            raise ParameterError(f"r_limit must be >= 1 (paper, Eq. 18), got {self.r_limit}")
        if self.rho_0 <= 0.0 or self.rho_0_suppress <= 0.0 or self.sigma_rho <= 0.0 or self.d_min <= 0.0:
            raise ParameterError("rho_0, rho_0_suppress, sigma_rho and d_min must be > 0")


@dataclass(frozen=True)
class ToolParams:
    """Eq. 22–33 of the manipulator (tool behaviours and joint-space retract)."""

    k_pose: float = 1.5  # 1/s, nu_tar = k_pose * pose_error before scaling (Section IV-A)
    nu_max: float = 0.25  # m/s, linear tool speed limit of nu_tar
    omega_max: float = 0.8  # rad/s, angular tool speed limit of nu_tar
    lambda_tar: float = 4.0  # 1/s, Eq. 23
    lambda_obs_theta: float = 3.0  # 1/s, Eq. 25
    c_obs: float = 8.0  # 1/m, Eq. 25 decay with distance
    sigma_theta: float = 0.6  # rad, Eq. 25
    lambda_obs_v: float = 2.0  # 1/s, Eq. 28
    v_min: float = 0.01  # m/s, Eq. 28
    k_obs: float = 1.0  # 1/s, Eq. 28: v_max,i = k_obs * |n_i|
    alpha_tar: float = 0.5  # Section IV-C
    r_gain: float = 3.0  # Eq. 30
    r_limit: float = 1.5  # Eq. 30
    # Eq. 30's dist_min (extension, as the platform's Eq. 18): only obstacles on the way to the
    # target, within path_radius of the straight tool path (tool.closest_tool_obstacle_on_the_way);
    # False: the nearest anywhere. path_radius: the gripper's capsule (0.045 m) and 1.5 cm.
    eq30_on_the_way: bool = True
    path_radius: float = 0.06  # m
    rho_0: float = 1.0 / 0.25  # 1/m, Eq. 31-32: obstacles within 25 cm of the tool activate avoidance
    sigma_rho: float = 2.0  # 1/m, Eq. 32
    d_min: float = 1e-3  # m, clamp for |n_i| and d_tar
    lambda_retract: float = 1.0  # 1/s, Eq. 33
    qd_max: float = 0.5  # rad/s, Eq. 33 norm bound on the retract joint velocity
    competition: CompetitionParams = field(default_factory=lambda: CompetitionParams(tau=0.1, w_floor=0.02))

    def __post_init__(self):
        if self.r_limit < 1.0:
            raise ParameterError(f"r_limit must be >= 1, got {self.r_limit}")
        if min(self.nu_max, self.omega_max, self.lambda_retract, self.qd_max, self.d_min) <= 0.0:
            raise ParameterError("nu_max, omega_max, lambda_retract, qd_max and d_min must be > 0")
        if self.sigma_theta <= 0.0 or self.sigma_rho <= 0.0 or self.rho_0 <= 0.0:
            raise ParameterError("sigma_theta, sigma_rho and rho_0 must be > 0")
        if not math.isfinite(self.lambda_tar):
            raise ParameterError("lambda_tar must be finite")
