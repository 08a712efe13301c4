"""Building the IK quadratic program (separate from solving it, so tests can inspect it)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from shared.ik.exceptions import IKInputError
from shared.ik.limits import velocity_box
from shared.ik.params import IKParams


class IKProblem(NamedTuple):
    """Box QP: minimise ½ q̇ᵀ H q̇ + cᵀ q̇ subject to lower ≤ q̇ ≤ upper.

    Attributes:
        H: Hessian (7, 7), symmetric positive definite.
        c: linear term (7,).
        lower: lower velocity bounds [rad/s] (7,).
        upper: upper velocity bounds [rad/s] (7,), upper ≥ lower.
    """

    H: np.ndarray
    c: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _as_finite(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise IKInputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise IKInputError(f"{name} must be finite, got {arr!r}")
    return arr


class PointTask(NamedTuple):
    """A soft secondary task ``weight ‖J q̇ − v‖²`` (e.g. push the elbow away from an obstacle).

    Attributes:
        J: linear Jacobian of a point (3, 7) [m/rad].
        v: desired velocity of that point [m/s] (3,).
        weight: relative to the tool task (dimensionless, ≥ 0).
    """

    J: np.ndarray
    v: np.ndarray
    weight: float


def build_ik(q, qd_prev, J, xdot, h: float, params: IKParams, point_tasks=()) -> IKProblem:
    """QP of the paper's ref. [23] IK (docs/protocols.md): min ‖W(J q̇ − ẋ)‖² + damping + posture, in a box.

    Objective, expanded to ½ q̇ᵀ H q̇ + cᵀ q̇ (constant dropped):
    ``‖W(J q̇ − ẋ)‖² + d‖q̇‖² + p‖N(q̇ − k_p(q_posture − q))‖²`` halved, so
    ``H = JᵀW²J + d I + p N`` and ``c = −JᵀW²ẋ − p N k_p (q_posture − q)``.
    N (symmetric, N² = N) projects onto the null space of J, so the posture
    term moves the elbow but neither damps nor pulls the tool: without active
    bounds J q̇ is the same as with p = 0.

    Args:
        q: joint positions [rad] (7,).
        qd_prev: joint velocities of the last command [rad/s] (7,).
        J: tool Jacobian (6, 7), rows [v; ω], same frame as ``xdot``.
        xdot: desired tool velocity screw [m/s, rad/s] (6,).
        h: control period [s], > 0.
        params: :class:`IKParams`.
        point_tasks: optional :class:`PointTask` terms added as ``weight ‖J_p q̇ − v_p‖²``.

    Raises:
        IKInputError: a shape is wrong, a value not finite, or h ≤ 0.
    """
    q = _as_finite("q", q, (7,))
    qd_prev = _as_finite("qd_prev", qd_prev, (7,))
    J = _as_finite("J", J, (6, 7))
    xdot = _as_finite("xdot", xdot, (6,))
    if not (math.isfinite(h) and h > 0.0):
        raise IKInputError(f"h must be finite and > 0, got {h}")

    JtW = J.T * np.square(params.task_weights)
    H = JtW @ J
    H.flat[::8] += params.damping  # the diagonal of the 7x7
    c = -(JtW @ xdot)
    if params.posture_weight > 0.0:
        pull = params.posture_gain * (-q if params.posture is None else params.posture - q)
        N = nullspace_projector(J)
        H += params.posture_weight * N
        c -= N @ (params.posture_weight * pull)
    for task in point_tasks:
        Jp = _as_finite("point task J", task.J, (3, 7))
        vp = _as_finite("point task v", task.v, (3,))
        if not (np.isfinite(task.weight) and task.weight >= 0.0):
            raise IKInputError(f"point task weight must be finite and >= 0, got {task.weight}")
        H += task.weight * (Jp.T @ Jp)
        c -= task.weight * (Jp.T @ vp)
    box = velocity_box(q, qd_prev, h, params.joint_limits, params.velocity_limits, params.accel_limits)
    return IKProblem(H, c, box.lower, box.upper)


def nullspace_projector(J: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Projector (7, 7) onto the null space of J: I − Jᵀ(JJᵀ + εI)⁻¹J.

    The small ε keeps it defined at singular configurations, where it slightly
    under-projects instead of blowing up.
    """
    JJt = J @ J.T
    JJt.flat[:: J.shape[0] + 1] += eps
    _, X, info = lapack.dposv(JJt, J)
    if info != 0:  # cannot happen for eps > 0 and finite J; fall back rather than fail the tick
        X = np.linalg.lstsq(JJt, J, rcond=None)[0]
    return np.eye(J.shape[1]) - J.T @ X


def objective(problem: IKProblem, qd: np.ndarray) -> float:
    """Value of ½ q̇ᵀ H q̇ + cᵀ q̇ (for comparing solutions)."""
    return float(0.5 * qd @ problem.H @ qd + problem.c @ qd)
