"""One call: check inputs, build the QP, solve it with the chosen backend."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from shared.ik.exceptions import IKInputError, IKSolveError
from shared.ik.params import IKParams
from shared.ik.problem import IKProblem, build_ik
from shared.ik.solve_box import solve_ik_box
from shared.ik.solve_clarabel import solve_ik_clarabel
from shared.ik.solve_cvxpy import solve_ik_cvxpy

SOLVERS: dict[str, Callable[[IKProblem], np.ndarray]] = {
    "box": solve_ik_box,  # fast path (default): numpy active set
    "clarabel": solve_ik_clarabel,  # Clarabel's own API
    "cvxpy": solve_ik_cvxpy,  # readable reference
}


def solve_problem(problem: IKProblem, solver: str = "box") -> np.ndarray:
    """Solve a built problem with ``solver`` (a key of :data:`SOLVERS`); returns q̇ (7,) [rad/s].

    Raises:
        IKInputError: unknown solver name.
        IKSolveError: the backend failed or returned a non-finite answer.
    """
    try:
        backend = SOLVERS[solver]
    except KeyError:
        raise IKInputError(f"unknown IK solver {solver!r}, expected one of {sorted(SOLVERS)}") from None
    qd = backend(problem)
    if not np.all(np.isfinite(qd)):
        raise IKSolveError(f"{solver} returned a non-finite q̇ {qd!r}", status="non_finite", problem=problem)
    return qd


def solve_ik(q, qd_prev, J, xdot, h: float, params: IKParams, solver: str = "box") -> np.ndarray:
    """Joint velocities (7,) [rad/s] realising the tool screw ``xdot`` within the joint limits (ref. [23]).

    Raises:
        IKInputError: bad shapes, non-finite inputs, h ≤ 0, unknown solver.
        IKSolveError: the QP solve failed (callers command zero velocity and count it).
    """
    return solve_problem(build_ik(q, qd_prev, J, xdot, h, params), solver)
