"""Sensor and ground-truth messages of the simulated robot, built from a ``World``.

Each function returns the message fields (without stamp/seq/tick, which the bus adds).
Noise generators are passed in so each sensor has its own stream: switching the camera
off does not change the laser noise or the trajectory.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared import robot
from shared.sensor_config import SensorConfig
from sim import errors
from sim.laser import cast_beams, cast_scan
from sim.world import World

LASER_RANGE_STD = 0.01  # m, LMS291 statistical error (1 sigma, 8 m mode) before cm quantisation
SWEEP_CHUNKS = 4  # a scan taken while moving is cast from this many poses along its sweep


class LaserConfig(NamedTuple):
    """Beam layout: beams over fov (rad) centred on the laser x axis, right to left."""

    beams: int = 181
    fov: float = math.pi
    range_std: float = LASER_RANGE_STD
    range_max: float = robot.LASER_RANGE_MAX
    resolution: float = robot.LASER_RESOLUTION

    def angles(self) -> np.ndarray:
        return np.linspace(-self.fov / 2.0, self.fov / 2.0, self.beams)


def laser_pose(world: World, back: float = 0.0) -> tuple[np.ndarray, float]:
    """Laser origin (2,) in the world and its heading (rad); ``back``: that fraction of the last
    step ago (0 now, 1 at the previous tick), for a scan older than the odometry."""
    p = world.platform
    x, y, theta = p.x, p.y, p.theta
    if back > 0.0 and world.prev_pose is not None:
        x, y, theta = errors.interpolate_pose(world.prev_pose, np.array([x, y, theta]), back)
    c, s = math.cos(theta), math.sin(theta)
    mx, my, _ = robot.LASER_MOUNT
    return np.array([x + c * mx - s * my, y + s * mx + c * my]), float(theta)


def _exact_scan(world: World, config: LaserConfig, latency: float, sweep: float, dt: float) -> np.ndarray:
    """Exact ranges (N,) of a scan taken ``latency`` s before now, its beams spread over ``sweep`` s
    (the first beam the oldest): cast in chunks from where the laser was when each chunk was taken."""
    segments, circles = world.static_geometry()
    movers = world.movers()
    if len(movers):
        circles = np.vstack([circles, np.column_stack([movers, world.mover_radii()])])
    angles = config.angles()
    if latency <= 0.0 and sweep <= 0.0:
        origin, heading = laser_pose(world)
        return cast_scan(origin, heading, angles, segments, circles, config.range_max)
    # Each chunk's beams from the laser's pose when the chunk was taken; one cast for all of them.
    origins, directions = np.empty((angles.size, 2)), np.empty(angles.size)
    for chunk in np.array_split(np.arange(angles.size), SWEEP_CHUNKS):
        age = latency + sweep * (1.0 - (chunk.mean() / max(angles.size - 1, 1)))
        origin, heading = laser_pose(world, min(age / dt, 1.0))
        origins[chunk] = origin
        directions[chunk] = float(heading) + angles[chunk]
    return cast_beams(origins, directions, segments, circles, config.range_max)


def scan_ranges(world: World, config: LaserConfig, rng: np.random.Generator | None,
                model: SensorConfig | None = None, laser_errors: errors.LaserErrors | None = None,
                dt: float = 0.05) -> np.ndarray:
    """Ranges (N,) m: exact ray casting against walls, box edges, circles and movers, then the error
    models of ``model`` (sim/errors.py; None: Gaussian noise only), rounded to the resolution and
    clipped to [0, range_max]. A beam that hits nothing reports range_max (the LMS291's "no echo"
    value in this project)."""
    latency = 0.0
    if model is not None and rng is not None and model.laser_latency[1] > 0.0:
        latency = float(rng.uniform(*model.laser_latency))
    sweep = model.laser_sweep if model is not None else 0.0
    exact = _exact_scan(world, config, latency, sweep, dt)
    return errors.corrupt_ranges(exact, config.range_max, config.range_std, config.resolution,
                                 model, laser_errors, rng)


def scan_message(world: World, config: LaserConfig, rng: np.random.Generator | None,
                 model: SensorConfig | None = None, laser_errors: errors.LaserErrors | None = None,
                 dt: float = 0.05) -> dict:
    angles = config.angles()
    return {
        "ranges": scan_ranges(world, config, rng, model, laser_errors, dt),
        "angle_min": float(angles[0]),
        "angle_increment": float(angles[1] - angles[0]) if config.beams > 1 else config.fov,
        "range_max": float(config.range_max),
    }


def odom_message(world: World) -> dict:
    p = world.platform
    return {"v_left": p.v_left, "v_right": p.v_right, "dist_left": p.dist_left, "dist_right": p.dist_right,
            "yaw_rate": p.yaw_rate, "pitch": p.pitch}


def joints_message(world: World, noise_std: float = 0.0, rng: np.random.Generator | None = None) -> dict:
    """Joint positions and applied speeds; q with encoder noise of noise_std rad when rng is given."""
    q = world.arm.q.copy()
    if rng is not None and noise_std > 0.0:
        q = q + rng.normal(0.0, noise_std, q.shape)
    return {"q": q, "qd": world.arm.qd.copy()}


def gripper_message(world: World) -> dict:
    return {"opening": float(world.gripper.opening), "holding": world.gripper.holding}


def camera_pose(world: World) -> np.ndarray:
    """Camera (4, 4) in the world: world <- platform <- arm base <- tool <- camera."""
    return world.tool_pose() @ robot.camera_in_tool()


def camera_message(image: np.ndarray) -> dict:
    """The sensor/camera message of a rendered (H, W, 3) uint8 BGR image."""
    h, w = image.shape[:2]
    return {"width": int(w), "height": int(h), "encoding": "bgr8",
            "data": np.ascontiguousarray(image, dtype=np.uint8).tobytes(), "K": robot.camera_matrix()}


def _finite(value: float) -> float:
    """Clearances start at +inf (nothing near yet); msgpack and the schemas want finite numbers."""
    return float(value) if math.isfinite(value) else 1e6


def truth_state(world: World) -> dict:
    """Ground truth: pose, tool pose (4x4 world), joints, gripper, objects, clearances, counters."""
    p = world.platform
    return {
        "t": world.t,
        "x": p.x, "y": p.y, "theta": p.theta,
        "v": p.v, "omega": p.omega, "pitch": p.pitch, "drift": p.drift,
        "tool_pose": world.tool_pose(),
        "q": world.arm.q.copy(), "qd": world.arm.qd.copy(),
        "holding": world.gripper.holding,
        "gripper_opening": float(world.gripper.opening),
        "collision": world.collision,
        "platform_clearance": _finite(world.platform_contact.clearance),
        "arm_clearance": _finite(world.arm_contact.clearance),
        "min_platform_clearance": _finite(world.min_platform_clearance),
        "min_arm_clearance": _finite(world.min_arm_clearance),
        "held_clearance": _finite(world.held_contact.clearance),
        "min_part_clearance": {part: _finite(c) for part, c in world.min_part_clearance.items()},
        "objects": {name: pos.tolist() for name, pos in sorted(world.objects.items())},
        "objects_pushed": {name: float(d) for name, d in sorted(world.pushed.items())},
        "movers": world.movers().tolist(),
        "counters": world.counters.as_dict(),
        # sim time the last wheel command came (-1: none yet): stop latencies in the sim's own time
        "wheel_cmd_t": float(world.wheel_cmd.stamp) if world.wheel_cmd is not None and not world.wheel_cmd.lost else -1.0,
    }
