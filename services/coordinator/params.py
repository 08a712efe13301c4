"""The run-time parameters of the coordinator: the upper level, Eq. 3–7 (``params``: ``TopLevelParams``).

The cross-parameter rule d_threshold_manip > d_threshold_mobile (Eq. 5) is ``TopLevelParams``'s own check.
"""

from __future__ import annotations

from shared.params import Param

PARAMS = (
    Param("tau", "params.competition.tau", "float", "s", 0.01, 5.0, "Eq. 3: τ_b of the upper level (Mobile, Acquisition, Retract)"),
    Param("noise_std", "params.competition.noise_std", "float", "1/√s", 0.0, 0.5, "Eq. 3: std of the Wiener noise on the weights"),
    Param("k_alpha_mobile", "params.k_alpha_mobile", "float", "1/m", 0.1, 50.0, "Eq. 4: steepness of α_mobile"),
    Param("d_threshold_mobile", "params.d_threshold_mobile", "float", "m", 0.02, 1.0, "Eq. 4: the platform stops within this of its target"),
    Param("k_alpha_manip", "params.k_alpha_manip", "float", "1/m", 0.1, 50.0, "Eq. 5–6: steepness of α_acquisition, γ"),
    Param("d_threshold_manip", "params.d_threshold_manip", "float", "m", 0.05, 3.0,
          "Eq. 5–6: the arm acquires within this (> d_threshold_mobile)"),
    Param("k_gamma_retract", "params.k_gamma_retract", "float", "1/rad", 0.1, 100.0, "Eq. 7: steepness of γ_retract,mobile"),
    Param("epsilon_q", "params.epsilon_q", "float", "rad", 0.01, 1.0, "Eq. 7: |q − q_home| counted as home"),
    Param("gamma_retract_scale", "params.gamma_retract_scale", "float", "-", 1.0, 5.0, "Eq. 7 scaled so γ > α with the arm out (1: the paper)"),
)
