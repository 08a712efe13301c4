"""A pure simulated drive for the localization tests and benchmark: true motion, noisy odometry, cast scans.

No network and no clock: a unicycle follows waypoints, odometry is the true wheel
increments plus noise drawn from the filter's own process-noise model (so the NEES
test checks the filter, not a model mismatch), and scans come from sim.laser.cast_scan
with Gaussian range noise and the LMS291's 1 cm quantisation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from services.localization.step import OdomReading, ScanReading
from services.localization.odometry import MotionNoise
from shared.geometry import wrap_angle
from shared.robot import LASER_MOUNT, LASER_RANGE_MAX, LASER_RESOLUTION, WHEELBASE
from sim.laser import cast_scan

SCAN_ANGLES = np.linspace(-math.pi / 2, math.pi / 2, 181)  # as the simulator: 181 beams over 180°, right to left
RANGE_SIGMA = 0.01  # m, Gaussian range noise of the synthetic scans


class DriveStep(NamedTuple):
    """Ground-truth pose (3,) after the step, and the sensor readings of the step."""

    truth: np.ndarray
    odom: OdomReading
    scan: ScanReading


def noisy_scan(pose: np.ndarray, segments: np.ndarray, circles: np.ndarray, rng: np.random.Generator,
               sigma: float = RANGE_SIGMA) -> ScanReading:
    """A scan from the laser mounted on the platform at pose (3,): noise, 1 cm quantisation, no-returns at max."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    origin = np.array([x + c * LASER_MOUNT[0] - s * LASER_MOUNT[1], y + s * LASER_MOUNT[0] + c * LASER_MOUNT[1]])
    r = cast_scan(origin, th, SCAN_ANGLES, segments, circles, LASER_RANGE_MAX)
    hit = r < LASER_RANGE_MAX
    r = np.where(hit, r + rng.normal(0.0, sigma, r.shape), r)
    r = np.clip(np.round(r / LASER_RESOLUTION) * LASER_RESOLUTION, 0.0, LASER_RANGE_MAX)
    inc = float(SCAN_ANGLES[1] - SCAN_ANGLES[0])
    return ScanReading(r, float(SCAN_ANGLES[0]), inc, LASER_RANGE_MAX)


def mover_circles(waypoints: list[np.ndarray], speeds: list[float], radius: float, t: float) -> np.ndarray:
    """Circles (K, 3) of movers walking back and forth between their two waypoints at speed."""
    rows = []
    for (a, b), v in zip(waypoints, speeds):
        length = float(np.linalg.norm(b - a))
        phase = (v * t) % (2 * length)
        f = phase / length if phase <= length else 2.0 - phase / length
        p = a + f * (b - a)
        rows.append([p[0], p[1], radius])
    return np.array(rows, dtype=float).reshape(-1, 3)


def simulate_drive(
    start: np.ndarray,
    waypoints: np.ndarray,
    segments: np.ndarray,
    circles: np.ndarray,
    rng: np.random.Generator,
    n_steps: int,
    dt: float = 0.05,
    noise: MotionNoise = MotionNoise(),
    movers=None,
    speed: float = 0.6,
) -> list[DriveStep]:
    """Drive from start (3,) through waypoints (K, 2), n_steps of dt. movers(t) -> (K, 3) extra circles."""
    pose = np.asarray(start, dtype=float).copy()
    dist = np.zeros(2)
    target = 0
    steps = []
    for k in range(n_steps):
        goal = waypoints[min(target, len(waypoints) - 1)]
        to_goal = goal - pose[:2]
        if np.linalg.norm(to_goal) < 0.3 and target < len(waypoints) - 1:
            target += 1
        err = float(wrap_angle(math.atan2(to_goal[1], to_goal[0]) - pose[2]))
        v = speed * max(0.0, math.cos(err)) * min(1.0, float(np.linalg.norm(to_goal)))
        w = float(np.clip(1.5 * err, -1.0, 1.0))
        d_true = np.array([v * dt - w * dt * WHEELBASE / 2.0, v * dt + w * dt * WHEELBASE / 2.0])
        ds, dth = d_true.mean(), (d_true[1] - d_true[0]) / WHEELBASE
        mid = pose[2] + 0.5 * dth
        pose = np.array([pose[0] + ds * math.cos(mid), pose[1] + ds * math.sin(mid), float(wrap_angle(pose[2] + dth))])
        # Measured increments carry the model's noise; the additive terms act on the pose directly.
        d_meas = d_true + rng.normal(0.0, 1.0, 2) * np.sqrt((noise.slip_std * d_true) ** 2 + (noise.speed_std * dt) ** 2)
        pose = pose + rng.normal(0.0, 1.0, 3) * np.sqrt([noise.var_xy_step, noise.var_xy_step, noise.var_theta_step])
        dist = dist + d_meas
        extra = movers(k * dt) if movers is not None else np.zeros((0, 3))
        scan = noisy_scan(pose, segments, np.vstack([circles, extra]), rng)
        steps.append(DriveStep(pose.copy(), OdomReading(dist.copy(), d_meas / dt, dt), scan))
    return steps
