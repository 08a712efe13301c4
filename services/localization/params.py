"""The run-time parameters of localization: the filter's noise and its lost/gate settings (``params``:
``LocalizerParams``, its odometry process noise in ``params.noise``)."""

from __future__ import annotations

from shared.params import Param

PARAMS = (
    Param("slip_std", "params.noise.slip_std", "float", "-", 0.0, 0.5, "odometry noise: relative std of each wheel's distance"),
    Param("speed_std", "params.noise.speed_std", "float", "m/s", 0.0, 0.5, "odometry noise: white noise of the wheel speeds"),
    Param("var_xy_step", "params.noise.var_xy_step", "float", "m²", 0.0, 1e-2, "additive position variance per prediction"),
    Param("var_theta_step", "params.noise.var_theta_step", "float", "rad²", 0.0, 1e-2, "additive heading variance per prediction"),
    Param("gate_chi2", "params.gate_chi2", "float", "-", 1.0, 100.0, "Mahalanobis gate of a line update (χ², 2 DOF)"),
    Param("lost_after_scans", "params.lost_after_scans", "int", "scans", 1, 1000, "scans without a matched line before not tracking"),
    Param("lost_position_std", "params.lost_position_std", "float", "m", 0.01, 5.0, "position std above which not tracking"),
    Param("lost_heading_std", "params.lost_heading_std", "float", "rad", 0.005, 3.0, "heading std above which not tracking"),
    Param("inflate_factor", "params.inflate_factor", "float", "-", 1.0, 100.0, "covariance factor when lines keep being gated"),
)
