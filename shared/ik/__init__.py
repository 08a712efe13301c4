"""QP inverse kinematics of the paper's ref. [23] with joint position, velocity and acceleration limits.

Build (:func:`build_ik` → :class:`IKProblem`) is separate from solving
(:func:`solve_problem` / :func:`solve_ik`, backends in :data:`SOLVERS`).
"""

from shared.ik.exceptions import IKError, IKInputError, IKSolveError
from shared.ik.limits import VelocityBox, braking_velocity_bound, velocity_box
from shared.ik.params import IKParams
from shared.ik.problem import (
    IKProblem,
    PointTask,
    build_ik,
    nullspace_projector,
    objective,
)
from shared.ik.solve_box import solve_box_qp, solve_ik_box
from shared.ik.solve_clarabel import solve_ik_clarabel
from shared.ik.solve_cvxpy import solve_ik_cvxpy
from shared.ik.solve_ik import SOLVERS, solve_ik, solve_problem

__all__ = [
    "IKError",
    "IKInputError",
    "IKSolveError",
    "IKParams",
    "IKProblem",
    "PointTask",
    "SOLVERS",
    "VelocityBox",
    "braking_velocity_bound",
    "build_ik",
    "nullspace_projector",
    "objective",
    "solve_box_qp",
    "solve_ik",
    "solve_ik_box",
    "solve_ik_clarabel",
    "solve_ik_cvxpy",
    "solve_problem",
    "velocity_box",
]
