"""The run-time parameters of perception: the visual servo's gains and limit, the alignment tolerances
(``config``: ``PerceptionConfig``)."""

from __future__ import annotations

from shared.params import Param

PARAMS = (
    Param("gain_lateral", "config.servo.gain_lateral", "float", "1/s", 0.05, 5.0, "§V-A: visual servo centring gain"),
    Param("gain_depth", "config.servo.gain_depth", "float", "1/s", 0.05, 5.0, "§V-A: visual servo approach gain"),
    Param("max_speed", "config.servo.max_speed", "float", "m/s", 0.005, 0.25, "§V-A: norm limit of the servo twist", safety=True),
    Param("aligned_lateral", "config.aligned_lateral", "float", "m", 0.0005, 0.015, "aligned: lateral tolerance at the pre-grasp pose"),
    Param("aligned_depth", "config.aligned_depth", "float", "m", 0.0005, 0.03, "aligned: depth tolerance at the pre-grasp pose"),
)
