"""The ``[sensors]`` table of a scenario: how imperfect the simulated sensors and the map are.

A named ``profile`` gives every value; any field may be overridden in the table. ``realistic`` (the
default) follows the datasheets (docs/scenarios.md, "Sensors"); ``ideal`` is the simulator as it
was before the error models: 1 cm Gaussian laser noise with cm rounding, 2 % wheel slip and
nothing systematic. Pure data: the models that apply these numbers are in ``sim/errors.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

# LMS291 datasheet: systematic error ±35 mm (mm mode, 1-8 m). A per-unit bias plus a per-beam
# fixed pattern beyond this is not an LMS291 any more.
LASER_SYSTEMATIC_MAX = 0.035  # m
# The LMS291's two range modes: (range_max m, resolution m).
LASER_MODES = {"8m": (8.0, 0.001), "80m": (80.0, 0.01)}


@dataclass(frozen=True)
class SensorConfig:
    """Error model settings (units in the names' docs; ranges [lo, hi] draw a magnitude uniformly and a random sign).

    laser_mode: "8m" (8 m, mm resolution) or "80m" (80 m, cm resolution), the LMS291's modes.
    laser_resolution [m]: range quantisation (default: the mode's).
    laser_noise [m]: 1-sigma statistical range error per beam and scan.
    laser_bias [m]: per-unit range bias, drawn once uniformly in ±laser_bias.
    laser_pattern [m]: per-beam fixed range error, drawn once per beam uniformly in ±laser_pattern.
    laser_outliers: fraction of beams per scan that return nothing (range_max) or a spurious short range.
    laser_mixed_pixels: probability that a depth edge (> 0.2 m jump between two beams) gives one mixed pixel: a range
        between the two surfaces on one of the two beams.
    laser_latency [s]: [lo, hi] age of a scan against odometry, drawn per scan.
    laser_sweep [s]: time the mirror takes over the 180° (the first beam is the oldest).
    map_offset [m], map_rotation [deg]: each wall and obstacle of the world differs from the map by up to this.
    unmapped_obstacles: indices into the scenario's obstacles that the world has but the robot's map lacks.
    odom_wheel_scale: [lo, hi] relative wheel-radius error per wheel.
    odom_track_width: [lo, hi] relative error of the effective track width.
    odom_slip_accel [1/(m/s²)]: extra relative slip std per m/s² of acceleration.
    gyro_bias [rad/s]: constant bias drawn in ±gyro_bias; gyro_drift [rad/s/√s]: random walk of the bias.
    camera_noise [grey levels]: 1-sigma pixel noise; camera_brightness: brightness gain varies within ±this;
    camera_intrinsics: relative focal length / principal point error of the published K; camera_latency [frames].
    joint_noise [rad]: 1-sigma joint encoder noise.
    """

    profile: str = "realistic"
    laser_mode: str = "8m"
    laser_resolution: float = 0.001
    laser_noise: float = 0.01
    laser_bias: float = 0.01
    laser_pattern: float = 0.01
    laser_outliers: float = 0.01
    laser_mixed_pixels: float = 0.5
    laser_latency: tuple[float, float] = (0.01, 0.03)
    laser_sweep: float = 0.0067
    map_offset: float = 0.02
    map_rotation: float = 0.3
    unmapped_obstacles: tuple[int, ...] = ()
    odom_wheel_scale: tuple[float, float] = (0.005, 0.01)
    odom_track_width: tuple[float, float] = (0.01, 0.03)
    odom_slip_accel: float = 0.01
    gyro_bias: float = 0.005
    gyro_drift: float = 0.0005
    camera_noise: float = 3.0
    camera_brightness: float = 0.15
    camera_intrinsics: float = 0.02
    camera_latency: int = 1
    joint_noise: float = 1e-4

    @property
    def laser_range_max(self) -> float:
        return LASER_MODES[self.laser_mode][0]


PROFILES: dict[str, SensorConfig] = {
    "realistic": SensorConfig(),
    "ideal": SensorConfig(
        profile="ideal", laser_mode="8m", laser_resolution=0.01, laser_noise=0.01, laser_bias=0.0, laser_pattern=0.0,
        laser_outliers=0.0, laser_mixed_pixels=0.0, laser_latency=(0.0, 0.0), laser_sweep=0.0, map_offset=0.0,
        map_rotation=0.0, odom_wheel_scale=(0.0, 0.0), odom_track_width=(0.0, 0.0), odom_slip_accel=0.0,
        gyro_bias=0.0, gyro_drift=0.0, camera_noise=0.0, camera_brightness=0.0, camera_intrinsics=0.0,
        camera_latency=0, joint_noise=0.0),
}
DEFAULT_PROFILE = "realistic"

_PAIRS = ("laser_latency", "odom_wheel_scale", "odom_track_width")
_UNIT_FRACTIONS = ("laser_outliers", "laser_mixed_pixels")


class SensorConfigError(ValueError):
    """A bad [sensors] field: which field and why (the scenario loader adds the file)."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"sensors.{field}: {message}")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise SensorConfigError(key, f"expected a finite number, got {value!r}")
    if value < 0:
        raise SensorConfigError(key, f"must be >= 0, got {value}")
    return float(value)


def sensor_config(table: dict | None) -> SensorConfig:
    """The SensorConfig of a [sensors] table (None or {}: the default profile). Raises SensorConfigError."""
    table = dict(table or {})
    profile = table.pop("profile", DEFAULT_PROFILE)
    if profile not in PROFILES:
        raise SensorConfigError("profile", f"expected one of {', '.join(sorted(PROFILES))}, got {profile!r}")
    base = PROFILES[profile]
    known = {f.name for f in fields(SensorConfig)} - {"profile"}
    values: dict[str, Any] = {}
    if "laser_mode" in table:
        mode = table.pop("laser_mode")
        if mode not in LASER_MODES:
            raise SensorConfigError("laser_mode", f"expected \"8m\" or \"80m\", got {mode!r}")
        values["laser_mode"] = mode
        values["laser_resolution"] = LASER_MODES[mode][1]  # the mode's, unless overridden below
    for key, value in table.items():
        if key not in known:
            raise SensorConfigError(key, f"unknown field (allowed: profile, {', '.join(sorted(known))})")
        if key in _PAIRS:
            if not isinstance(value, list) or len(value) != 2:
                raise SensorConfigError(key, f"expected [lo, hi], got {value!r}")
            lo, hi = _number(key, value[0]), _number(key, value[1])
            if lo > hi:
                raise SensorConfigError(key, f"lo {lo} > hi {hi}")
            values[key] = (lo, hi)
        elif key == "unmapped_obstacles":
            if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, int) or v < 0 for v in value):
                raise SensorConfigError(key, f"expected a list of obstacle indices, got {value!r}")
            values[key] = tuple(value)
        elif key == "camera_latency":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 5:
                raise SensorConfigError(key, f"expected a whole number of frames 0..5, got {value!r}")
            values[key] = value
        else:
            values[key] = _number(key, value)
    cfg = replace(base, **values)
    for key in _UNIT_FRACTIONS:
        if getattr(cfg, key) > 1.0:
            raise SensorConfigError(key, f"a fraction in [0, 1], got {getattr(cfg, key)}")
    if cfg.laser_bias + cfg.laser_pattern > LASER_SYSTEMATIC_MAX + 1e-12:
        raise SensorConfigError("laser_bias", f"laser_bias + laser_pattern = {cfg.laser_bias + cfg.laser_pattern:.3f} m "
                                f"exceeds the LMS291's systematic error of ±{LASER_SYSTEMATIC_MAX} m")
    if not 0.0 < cfg.laser_resolution <= 0.05:
        raise SensorConfigError("laser_resolution", f"expected (0, 0.05] m, got {cfg.laser_resolution}")
    if cfg.laser_latency[1] >= 0.05:
        raise SensorConfigError("laser_latency", f"must stay below one 20 Hz scan period (0.05 s), got {cfg.laser_latency[1]}")
    if cfg.camera_intrinsics > 0.2 or cfg.map_rotation > 5.0 or cfg.map_offset > 0.2:
        raise SensorConfigError("camera_intrinsics" if cfg.camera_intrinsics > 0.2 else
                                ("map_rotation" if cfg.map_rotation > 5.0 else "map_offset"),
                                "too large to be a calibration error (limits: 20 %, 5°, 0.2 m)")
    return cfg


def as_dict(cfg: SensorConfig) -> dict:
    """Plain values for metrics.json and logs."""
    out: dict = {}
    for f in fields(SensorConfig):
        v = getattr(cfg, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else (float(v) if isinstance(v, (float, np.floating)) else v)
    return out
