"""Parameters of the QP inverse kinematics, with units and validation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared import kinematics
from shared.ik.exceptions import IKInputError


def _default(values: np.ndarray):
    return field(default_factory=lambda: np.array(values, dtype=float))


@dataclass(frozen=True)
class IKParams:
    """Weights and limits of the IK QP.

    Attributes:
        damping: weight of ‖q̇‖² in the objective [(m/s)²/(rad/s)²]; > 0 keeps
            the Hessian positive definite, so the 7-DOF problem has one answer.
        posture_weight: weight of the posture term ‖q̇ − k_p (q_posture − q)‖²,
            which resolves the redundant DOF toward ``posture`` (0 turns it off).
        posture_gain: k_p of the posture term [1/s].
        posture: joint configuration the redundancy is pulled toward [rad] (7,);
            None means the middle of the joint range (all zeros for the LWR 4).
        task_weights: per-row weights of ‖W (J q̇ − ẋ)‖², rows [v; ω] (6,).
        joint_limits: symmetric position limits used by the QP [rad] (7,).
        velocity_limits: [rad/s] (7,).
        accel_limits: [rad/s²] (7,).
    """

    damping: float = 1e-4
    posture_weight: float = 1e-3
    posture_gain: float = 1.0
    posture: np.ndarray | None = None
    task_weights: np.ndarray = _default(np.ones(6))
    joint_limits: np.ndarray = _default(kinematics.JOINT_LIMITS - np.radians(2.0))
    velocity_limits: np.ndarray = _default(kinematics.VELOCITY_LIMITS)
    accel_limits: np.ndarray = _default(kinematics.ACCEL_LIMITS)

    def __post_init__(self):
        if not (np.isfinite(self.damping) and self.damping > 0.0):
            raise IKInputError(f"damping must be finite and > 0, got {self.damping}")
        if not (np.isfinite(self.posture_weight) and self.posture_weight >= 0.0):
            raise IKInputError(f"posture_weight must be finite and >= 0, got {self.posture_weight}")
        if not np.isfinite(self.posture_gain):
            raise IKInputError(f"posture_gain must be finite, got {self.posture_gain}")
        for name, n in (("task_weights", 6), ("joint_limits", 7), ("velocity_limits", 7), ("accel_limits", 7)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n,) or not np.all(np.isfinite(value)) or np.any(value <= 0.0):
                raise IKInputError(f"{name} must be ({n},) finite and > 0, got {value!r}")
        if self.posture is not None:
            posture = np.asarray(self.posture, dtype=float)
            if posture.shape != (7,) or not np.all(np.isfinite(posture)):
                raise IKInputError(f"posture must be (7,) finite, got {posture!r}")
