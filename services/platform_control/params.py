"""The run-time parameters of platform control (docs/parameters.md, "Run-time parameters").

Paths are from the service object: ``control`` is its ``ControlSettings``, ``control.params`` the
paper's ``PlatformParams`` (Eq. 8–21). The command limits are hard-bounded by the robot's datasheet
limits (``shared/robot.py``) and D_s from below: no set can make the base faster or bolder.
"""

from __future__ import annotations

from shared import robot
from shared.params import Param

P = "control.params."

PARAMS = (
    Param("tau", P + "competition.tau", "float", "s", 0.01, 5.0, "Eq. 3: τ_b of the platform's competition (target vs obstacles)"),
    Param("noise_std", P + "competition.noise_std", "float", "1/√s", 0.0, 0.5, "Eq. 3: std of the Wiener noise on the weights"),
    Param("lambda_tar_phi", P + "lambda_tar_phi", "float", "1/s", 0.0, 10.0, "Eq. 13: heading attractor strength"),
    Param("lambda_tar_v", P + "lambda_tar_v", "float", "1/s", 0.0, 10.0, "Eq. 14: speed attractor strength"),
    Param("k_tar", P + "k_tar", "float", "1/s", 0.0, 5.0, "Eq. 14: desired speed per metre to the target"),
    Param("v_des_max", P + "v_max", "float", "m/s", 0.0, robot.V_MAX, "Eq. 14: highest desired speed", safety=True),
    Param("lambda_obs_phi", P + "lambda_obs_phi", "float", "1/s", 0.0, 20.0, "Eq. 15: heading repellor strength per obstacle"),
    Param("c_obs", P + "c_obs", "float", "1/m", 0.0, 20.0, "Eq. 15: repellor decay with distance"),
    Param("safety_distance", P + "safety_distance", "float", "m", 0.1, 1.0,
          "Eq. 15: D_s, clearance kept beyond the footprint", safety=True),
    Param("lambda_obs_v", P + "lambda_obs_v", "float", "1/s", 0.0, 10.0, "Eq. 16: speed repellor strength per obstacle"),
    Param("v_min", P + "v_min", "float", "m/s", 0.0, 0.2, "Eq. 16: creep speed near obstacles", safety=True),
    Param("k_obs", P + "k_obs", "float", "1/s", 0.0, 1.0, "Eq. 16: v_max,i = k_obs · d_i", safety=True),
    Param("alpha_tar", P + "alpha_tar", "float", "-", 0.0, 1.0, "§III-C: competitive advantage of the target"),
    Param("r_gain", P + "r_gain", "float", "-", 0.0, 50.0, "Eq. 18: gain of γ_tar,obs"),
    Param("r_limit", P + "r_limit", "float", "-", 1.0, 10.0, "Eq. 18: ratio above which the target suppresses avoidance"),
    Param("eq18_on_the_way", P + "eq18_on_the_way", "bool", "-", 0, 0, "Eq. 18: only obstacles on the way count (extension)"),
    Param("rho_0", P + "rho_0", "float", "1/m", 0.05, 20.0, "Eq. 19: ρ above which avoidance has a positive advantage"),
    Param("rho_0_suppress", P + "rho_0_suppress", "float", "1/m", 0.05, 20.0, "Eq. 20: ρ above which the target is suppressed"),
    Param("sigma_rho", P + "sigma_rho", "float", "1/m", 0.01, 10.0, "Eq. 20: width of the suppression switch"),
    Param("heading_fade_distance", P + "heading_fade_distance", "float", "m", 0.0, 1.0,
          "Eq. 13 faded out within this of the target (extension)"),
    Param("v_max", "control.v_max", "float", "m/s", 0.0, robot.V_MAX, "hard limit of the commanded speed", safety=True),
    Param("a_max", "control.a_max", "float", "m/s²", 0.1, robot.A_MAX, "hard limit of the commanded acceleration (and the braking guard's)",
          safety=True),
    Param("yaw_rate_max", "control.yaw_rate_max", "float", "rad/s", 0.0, robot.YAW_RATE_MAX, "hard limit of the commanded yaw rate",
          safety=True),
    Param("yaw_acc_max", "control.yaw_acc_max", "float", "rad/s²", 0.1, robot.YAW_ACC_MAX, "hard limit of the commanded yaw acceleration",
          safety=True),
    Param("stop_margin", "control.stop_margin", "float", "m", 0.03, 0.5, "clearance the braking guard keeps in reserve", safety=True),
)


def rules():
    """Eq. 19–20: the target is suppressed (Eq. 20) only where avoidance already has an advantage (Eq. 19)."""
    def suppress_inside_advantage(v):
        if v["rho_0_suppress"] < v["rho_0"]:
            return (f"rho_0_suppress ({v['rho_0_suppress']:g}) must be >= rho_0 ({v['rho_0']:g}): the target may be "
                    "suppressed (Eq. 20) only where avoidance has a positive advantage (Eq. 19)")
        return None

    def creep_below_limit(v):
        if v["v_min"] > v["v_max"]:
            return f"v_min ({v['v_min']:g}) must be <= v_max ({v['v_max']:g})"
        return None

    return (suppress_inside_advantage, creep_below_limit)
