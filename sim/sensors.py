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
from sim.laser import cast_scan
from sim.world import World

LASER_RANGE_STD = 0.01  # m, LMS291 statistical error (1 sigma, 8 m mode) before cm quantisation


class LaserConfig(NamedTuple):
    """Beam layout: beams over fov (rad) centred on the laser x axis, right to left."""

    beams: int = 181
    fov: float = math.pi
    range_std: float = LASER_RANGE_STD
    range_max: float = robot.LASER_RANGE_MAX
    resolution: float = robot.LASER_RESOLUTION

    def angles(self) -> np.ndarray:
        return np.linspace(-self.fov / 2.0, self.fov / 2.0, self.beams)


def laser_pose(world: World) -> tuple[np.ndarray, float]:
    """Laser origin (2,) in the world and its heading (rad)."""
    p = world.platform
    c, s = math.cos(p.theta), math.sin(p.theta)
    mx, my, _ = robot.LASER_MOUNT
    return np.array([p.x + c * mx - s * my, p.y + s * mx + c * my]), p.theta


def scan_ranges(world: World, config: LaserConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Ranges (N,) m: exact ray casting against walls, box edges, circles and movers, plus
    Gaussian noise, rounded to the resolution and clipped to [0, range_max]. A beam that hits
    nothing reports range_max (the LMS291's "no echo" value in this project)."""
    origin, heading = laser_pose(world)
    circles = world.scenario.circles()
    movers = world.movers()
    if len(movers):
        circles = np.vstack([circles, np.column_stack([movers, world.mover_radii()])])
    exact = cast_scan(origin, heading, config.angles(), world.scenario.segments(), circles, config.range_max)
    no_echo = exact >= config.range_max
    noisy = exact if rng is None else exact + rng.normal(0.0, config.range_std, exact.shape)
    quantised = np.round(noisy / config.resolution) * config.resolution
    out = np.clip(quantised, 0.0, config.range_max)
    out[no_echo] = config.range_max
    return out


def scan_message(world: World, config: LaserConfig, rng: np.random.Generator | None) -> dict:
    angles = config.angles()
    return {
        "ranges": scan_ranges(world, config, rng),
        "angle_min": float(angles[0]),
        "angle_increment": float(angles[1] - angles[0]) if config.beams > 1 else config.fov,
        "range_max": float(config.range_max),
    }


def odom_message(world: World) -> dict:
    p = world.platform
    return {"v_left": p.v_left, "v_right": p.v_right, "dist_left": p.dist_left, "dist_right": p.dist_right,
            "yaw_rate": p.yaw_rate, "pitch": p.pitch}


def joints_message(world: World) -> dict:
    return {"q": world.arm.q.copy(), "qd": world.arm.qd.copy()}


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
        "movers": world.movers().tolist(),
        "counters": world.counters.as_dict(),
    }
