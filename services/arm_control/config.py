"""Settings of the arm controller: one typed object, validated at start-up (docs/arm.md)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from services.arm_control.exceptions import ArmConfigError
from services.arm_control.obstacles import (
    PreparedObstacles,
    WorldObstacles,
    no_obstacles,
    prepare_obstacles,
)
from shared import kinematics, robot
from shared.dynamics import ToolParams
from shared.ik import SOLVERS, IKParams


@dataclass(frozen=True)
class LinkPoint:
    """A point on the arm kept clear of obstacles by a soft IK task (docs/arm.md, "Elbow and wrist").

    Attributes:
        name: for telemetry.
        frames: indices into ``kinematics.joint_frames``; the point is the mean of their origins.
        link: the frame the point is rigidly attached to (joints 1..link move it).
        radius: clearance radius [m] (the link housing, rounded up).
    """

    name: str
    frames: tuple[int, ...]
    link: int
    radius: float


# Elbow (joint 4 axis), forearm middle, wrist (joint 6 axis). The gripper body from the
# flange to the tool is covered by the tool's own obstacle behaviour (Eq. 24-32).
DEFAULT_LINK_POINTS = (
    LinkPoint("elbow", (3,), 3, 0.075),
    LinkPoint("forearm", (3, 5), 4, 0.07),
    LinkPoint("wrist", (5,), 5, 0.065),
)


@dataclass(frozen=True)
class ArmConfig:
    """Everything the per-tick step needs besides its inputs.

    Attributes:
        tool: tool behaviour parameters (Eq. 22-33), from ``shared.dynamics``.
        ik: QP IK parameters (ref. [23]).
        q_home: retract configuration [rad] (7,) (scenario ``robot.arm_home``).
        obstacles: known obstacle solids in the world frame.
        obstacle_cutoff: tool-obstacle distance beyond which an obstacle is left out [m].
        link_points: arm points kept clear by soft IK tasks.
        link_activation: clearance below which a link point is pushed away [m].
        link_support_activation: the same for the solid under the tool target [m] (≤ link_activation).
        link_gain: push speed per metre of intrusion [1/s].
        link_speed_max: cap on the push speed [m/s].
        link_weight: weight of a link task relative to the tool task.
        w_floor: least |w| kept for the tool weights, so a behaviour off for long can return.
        resync_threshold: measured and commanded q̇ differing by more than this [rad/s]
            means the arm did not follow (clipped, restarted): the IK restarts from the
            measured q̇.
        ik_solver: backend name, a key of ``shared.ik.SOLVERS``.
    """

    tool: ToolParams = field(default_factory=ToolParams)
    ik: IKParams = field(default_factory=IKParams)
    q_home: np.ndarray = field(default_factory=lambda: np.array(robot.ARM_HOME, dtype=float))
    obstacles: WorldObstacles = field(default_factory=lambda: no_obstacles(floor=True))
    obstacle_cutoff: float = 0.6
    link_points: tuple[LinkPoint, ...] = DEFAULT_LINK_POINTS
    # 5 cm, not 10: a band the link points sit in at a grasp makes the soft link task fight the
    # tool task and stop the reach short (2-3 cm for a can on a table, docs/arm.md §4).
    link_activation: float = 0.05
    link_gain: float = 4.0
    # The surface under the tool target (a table a grasp or place is on): the wrist sits a few
    # centimetres from its edge at a side grasp; only this band keeps it off (docs/arm.md §4).
    link_support_activation: float = 0.01
    link_speed_max: float = 0.2
    link_weight: float = 0.5
    w_floor: float = 0.01
    resync_threshold: float = 0.2
    ik_solver: str = "box"

    def __post_init__(self):
        q_home = np.asarray(self.q_home, dtype=float)
        if q_home.shape != (7,) or not np.all(np.isfinite(q_home)):
            raise ArmConfigError(f"q_home must be 7 finite joint angles, got {self.q_home!r}")
        if np.any(np.abs(q_home) > self.ik.joint_limits):
            raise ArmConfigError(f"q_home {q_home.tolist()} is outside the IK joint limits")
        for name in ("obstacle_cutoff", "link_activation", "link_support_activation", "link_gain", "link_speed_max",
                     "resync_threshold"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ArmConfigError(f"{name} must be finite and > 0, got {value}")
        if self.ik_solver not in SOLVERS:
            raise ArmConfigError(f"ik_solver {self.ik_solver!r}: expected one of {sorted(SOLVERS)}")
        if not (0.0 <= self.link_weight < np.inf and 0.0 <= self.w_floor < 1.0):
            raise ArmConfigError(f"link_weight must be >= 0 and w_floor in [0, 1), got {self.link_weight}, {self.w_floor}")

    # Constants the tick needs, computed on first use and kept (the config is frozen).

    @functools.cached_property
    def solids(self) -> PreparedObstacles:
        """``obstacles`` prepared for ``obstacle_vectors``."""
        return prepare_obstacles(self.obstacles)

    @functools.cached_property
    def point_weights(self) -> np.ndarray:
        """(1 + L, 9) weights that average frame origins (``kinematics.joint_frames``) into the
        points checked against obstacles: row 0 the tool centre point, then the link points."""
        M = np.zeros((1 + len(self.link_points), kinematics.N_JOINTS + 2))
        M[0, kinematics.N_JOINTS + 1] = 1.0
        for i, point in enumerate(self.link_points, start=1):
            M[i, list(point.frames)] = 1.0 / len(point.frames)
        return M

    @functools.cached_property
    def point_reach2(self) -> np.ndarray:
        """(1 + L,) squared distance within which a solid counts for each of those points:
        ``obstacle_cutoff`` for the tool, ``link_activation`` + radius for a link point."""
        reach = [self.obstacle_cutoff] + [self.link_activation + p.radius for p in self.link_points]
        return np.square(np.array(reach))
