"""Seeded sensor and map error models of the simulator (the ``[sensors]`` table, shared/sensor_config.py).

Pure: a ``SensorConfig`` and a generator go in, numbers come out. Per-run constants (the laser's
bias and fixed pattern, the wheel-scale and track-width errors, the gyro bias, the camera's
intrinsics error, the world's offsets from the map) are drawn once in ``draw_errors``; per-scan
and per-frame effects take the sensor's own generator. Figures and how they are measured:
docs/simulator.md, "Sensor error models".
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from shared.robot import camera_matrix
from shared.scenario import Obstacle, Scenario, Wall
from shared.sensor_config import SensorConfig

# Neighbouring beams whose exact ranges differ by more than this straddle a depth edge.
MIXED_PIXEL_JUMP = 0.2  # m
# A spurious return (dust, a reflection) comes from somewhere between this and the true surface.
SPURIOUS_MIN_RANGE = 0.1  # m


def signed_uniform(rng: np.random.Generator, lo_hi: tuple[float, float], size=None):
    """Magnitudes uniform in [lo, hi] with a random sign."""
    lo, hi = lo_hi
    mag = rng.uniform(lo, hi, size)
    sign = np.where(rng.random(size) < 0.5, -1.0, 1.0)
    return mag * sign if size is not None else float(mag * sign)


class LaserErrors(NamedTuple):
    """Per-unit range bias [m] and the per-beam fixed pattern (N,) [m]."""

    bias: float
    pattern: np.ndarray


class OdometryErrors(NamedTuple):
    """wheel_scale (2,): ground distance / measured distance − 1 per wheel (left, right);
    track_scale: effective track width / nominal − 1; gyro_bias [rad/s] at the start;
    slip_accel [1/(m/s²)]; gyro_drift [rad/s/√s]."""

    wheel_scale: np.ndarray
    track_scale: float
    gyro_bias: float
    slip_accel: float
    gyro_drift: float

    @staticmethod
    def zero() -> "OdometryErrors":
        return OdometryErrors(np.zeros(2), 0.0, 0.0, 0.0, 0.0)


class SensorErrors(NamedTuple):
    """Every per-run constant of the error models."""

    laser: LaserErrors
    odometry: OdometryErrors
    camera_K: np.ndarray  # (3, 3) the camera's true intrinsics (the published K is the nominal one)


def draw_errors(cfg: SensorConfig, beams: int, rng: np.random.Generator) -> SensorErrors:
    """The per-run constants of a simulated robot, seeded by rng (ideal profile: all zero)."""
    bias = float(rng.uniform(-cfg.laser_bias, cfg.laser_bias))
    pattern = rng.uniform(-cfg.laser_pattern, cfg.laser_pattern, beams)
    odo = OdometryErrors(
        wheel_scale=np.asarray(signed_uniform(rng, cfg.odom_wheel_scale, 2)),
        track_scale=float(signed_uniform(rng, cfg.odom_track_width)),
        gyro_bias=float(rng.uniform(-cfg.gyro_bias, cfg.gyro_bias)),
        slip_accel=cfg.odom_slip_accel,
        gyro_drift=cfg.gyro_drift,
    )
    K = camera_matrix().astype(float).copy()
    e = rng.uniform(-cfg.camera_intrinsics, cfg.camera_intrinsics, 4)
    K[0, 0] *= 1.0 + e[0]
    K[1, 1] *= 1.0 + e[1]
    K[0, 2] *= 1.0 + e[2]
    K[1, 2] *= 1.0 + e[3]
    return SensorErrors(LaserErrors(bias, pattern), odo, K)


def corrupt_ranges(exact: np.ndarray, range_max: float, noise_std: float, resolution: float,
                   cfg: SensorConfig | None, errors: LaserErrors | None,
                   rng: np.random.Generator | None) -> np.ndarray:
    """Measured ranges (N,) from exact ones: mixed pixels at depth edges, bias + fixed pattern,
    Gaussian noise, outliers (missing or spurious), quantisation, clipping to [0, range_max].

    A beam without an echo (exact ≥ range_max) reports range_max. cfg/errors None: noise and
    quantisation only (the ideal laser).
    """
    exact = np.asarray(exact, dtype=float)
    no_echo = exact >= range_max
    noisy = exact if rng is None else exact + rng.normal(0.0, noise_std, exact.shape)
    if rng is not None and cfg is not None and errors is not None:
        if cfg.laser_mixed_pixels > 0.0 and exact.size > 1:
            noisy = _mixed_pixels(noisy, exact, no_echo, cfg.laser_mixed_pixels, rng)
        noisy = noisy + errors.bias + errors.pattern[: exact.size]
        if cfg.laser_outliers > 0.0:
            hit = rng.random(exact.shape) < cfg.laser_outliers
            missing = hit & (rng.random(exact.shape) < 0.5)
            spurious = hit & ~missing & ~no_echo
            short = rng.uniform(SPURIOUS_MIN_RANGE, np.maximum(exact, SPURIOUS_MIN_RANGE + 1e-3))
            noisy = np.where(spurious, short, noisy)
            no_echo = no_echo | missing
    quantised = np.round(noisy / resolution) * resolution
    out = np.clip(quantised, 0.0, range_max)
    out[no_echo] = range_max
    return out


def _mixed_pixels(noisy: np.ndarray, exact: np.ndarray, no_echo: np.ndarray, p: float,
                  rng: np.random.Generator) -> np.ndarray:
    """At a depth edge between two beams (both with an echo, ranges more than MIXED_PIXEL_JUMP apart)
    the spot of one of them straddles the two surfaces: with probability p, one of the two (either,
    at random) reports a range anywhere between them — the LMS291's mixed pixels. One beam per edge:
    the 1° beams are wider apart than the spot."""
    out = noisy.copy()
    a, b = exact[:-1], exact[1:]
    edge = ~no_echo[:-1] & ~no_echo[1:] & (np.abs(b - a) > MIXED_PIXEL_JUMP) & (rng.random(a.shape) < p)
    right = rng.random(a.shape) < 0.5  # which of the two beams straddles
    u = rng.random(a.shape)
    idx = np.nonzero(edge)[0]
    beam = np.where(right[idx], idx + 1, idx)
    out[beam] = a[idx] + u[idx] * (b[idx] - a[idx])
    return out


def world_from_map(sc: Scenario, cfg: SensorConfig, rng: np.random.Generator) -> Scenario:
    """The simulated world: the scenario (the robot's map) with every wall moved along its normal by
    up to ±map_offset and turned about its middle by up to ±map_rotation, every obstacle moved by up to
    ±map_offset per axis and boxes turned by up to ±map_rotation. Objects, tasks and movers stay."""
    if cfg.map_offset == 0.0 and cfg.map_rotation == 0.0:
        return sc
    rot = math.radians(cfg.map_rotation)
    walls = []
    for w in sc.walls:
        mid, e = (w.start + w.end) / 2.0, w.end - w.start
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        a = float(rng.uniform(-rot, rot))
        c, s = math.cos(a), math.sin(a)
        R = np.array([[c, -s], [s, c]])
        shift = n * float(rng.uniform(-cfg.map_offset, cfg.map_offset))
        walls.append(Wall(mid + shift + R @ (w.start - mid), mid + shift + R @ (w.end - mid)))
    obstacles = []
    for ob in sc.obstacles:
        center = ob.center + rng.uniform(-cfg.map_offset, cfg.map_offset, 2)
        yaw = ob.yaw + float(rng.uniform(-rot, rot)) if ob.shape == "box" else ob.yaw
        obstacles.append(Obstacle(ob.shape, center, ob.height, ob.radius, ob.size.copy(), yaw))
    return replace(sc, walls=walls, obstacles=obstacles)


def interpolate_pose(prev: np.ndarray, now: np.ndarray, back: float) -> np.ndarray:
    """The pose a fraction ``back`` (0 = now, 1 = prev) of the last step ago; heading wrapped."""
    d = now - prev
    d[2] = math.atan2(math.sin(d[2]), math.cos(d[2]))
    return now - back * d


def brightness_gain(cfg: SensorConfig, t: float, phase: float) -> float:
    """Illumination factor at time t [s]: a slow swing (period 20 s) within ±camera_brightness
    plus a faster flicker (2.3 s) of a third of it: auto-exposure hunting and lights."""
    b = cfg.camera_brightness
    return 1.0 + b * (0.75 * math.sin(2 * math.pi * t / 20.0 + phase) + 0.25 * math.sin(2 * math.pi * t / 2.3 + 2 * phase))


def add_pixel_noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """image (H, W, 3) uint8 with extra Gaussian noise of sigma grey levels, clipped."""
    if sigma <= 0.0:
        return image
    from sim.camera import NOISE_SIGMA, _noise  # the renderer's seeded noise pool (cheap per frame)

    noisy = image.astype(np.float32) + _noise(rng, image.shape) * np.float32(sigma / NOISE_SIGMA)
    return np.clip(noisy + np.float32(0.5), 0.0, 255.0).astype(np.uint8)
