"""The run-time parameters of arm control: the tool behaviours (Eq. 22–33, ``config.tool``), the QP IK
weights (``config.ik``) and the arm's soft link tasks. Tool speed limits are hard-bounded."""

from __future__ import annotations

from shared.params import Param

T = "config.tool."

PARAMS = (
    Param("tau", T + "competition.tau", "float", "s", 0.01, 5.0, "Eq. 3: τ_b of the tool's competition (target vs obstacles)"),
    Param("k_pose", T + "k_pose", "float", "1/s", 0.0, 5.0, "§IV-A: ν_tar = k_pose · pose error"),
    Param("nu_max", T + "nu_max", "float", "m/s", 0.01, 0.5, "linear tool speed limit of ν_tar", safety=True),
    Param("omega_max", T + "omega_max", "float", "rad/s", 0.01, 1.5, "angular tool speed limit of ν_tar", safety=True),
    Param("lambda_tar", T + "lambda_tar", "float", "1/s", 0.0, 20.0, "Eq. 23: tool target attractor strength"),
    Param("lambda_obs_theta", T + "lambda_obs_theta", "float", "1/s", 0.0, 20.0, "Eq. 25: direction repellor strength"),
    Param("c_obs", T + "c_obs", "float", "1/m", 0.0, 50.0, "Eq. 25: repellor decay with distance"),
    Param("sigma_theta", T + "sigma_theta", "float", "rad", 0.05, 3.0, "Eq. 25: angular window"),
    Param("lambda_obs_v", T + "lambda_obs_v", "float", "1/s", 0.0, 20.0, "Eq. 28: speed repellor strength per obstacle"),
    Param("v_min", T + "v_min", "float", "m/s", 0.0, 0.05, "Eq. 28: creep speed near obstacles"),
    Param("k_obs", T + "k_obs", "float", "1/s", 0.0, 5.0, "Eq. 28: v_max,i = k_obs · |n_i|", safety=True),
    Param("alpha_tar", T + "alpha_tar", "float", "-", 0.0, 1.0, "§IV-C: competitive advantage of the target"),
    Param("r_gain", T + "r_gain", "float", "-", 0.0, 50.0, "Eq. 30: gain of γ_tar,obs"),
    Param("r_limit", T + "r_limit", "float", "-", 1.0, 10.0, "Eq. 30: ratio above which the target suppresses avoidance"),
    Param("rho_0", T + "rho_0", "float", "1/m", 0.5, 100.0, "Eq. 31–32: ρ above which avoidance has an advantage"),
    Param("sigma_rho", T + "sigma_rho", "float", "1/m", 0.01, 20.0, "Eq. 32: width of the switch"),
    Param("lambda_retract", T + "lambda_retract", "float", "1/s", 0.05, 5.0, "Eq. 33: retract attractor strength"),
    Param("qd_max", T + "qd_max", "float", "rad/s", 0.05, 1.0, "Eq. 33: norm bound on the retract joint velocity", safety=True),
    Param("ik_damping", "config.ik.damping", "float", "-", 1e-8, 1.0, "IK: weight of ‖q̇‖² (ref. [23])"),
    Param("ik_posture_weight", "config.ik.posture_weight", "float", "-", 0.0, 1.0, "IK: weight of the posture term"),
    Param("ik_posture_gain", "config.ik.posture_gain", "float", "1/s", 0.0, 10.0, "IK: gain of the posture term"),
    Param("link_activation", "config.link_activation", "float", "m", 0.01, 0.3, "clearance below which a link point is pushed away",
          safety=True),
    Param("link_gain", "config.link_gain", "float", "1/s", 0.1, 20.0, "push speed per metre of link intrusion"),
    Param("link_weight", "config.link_weight", "float", "-", 0.0, 10.0, "weight of a link task relative to the tool task"),
)
