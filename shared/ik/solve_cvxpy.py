"""Reference solver: the IK QP written out in cvxpy, solved by Clarabel. Readable, not fast."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from shared.ik.exceptions import IKSolveError
from shared.ik.problem import IKProblem

# Tighter than Clarabel's defaults (1e-8) so the reference is good to ~1e-9 in q̇.
_CLARABEL_OPTIONS = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}


def solve_ik_cvxpy(problem: IKProblem) -> np.ndarray:
    """Solve the box QP of ``problem`` with cvxpy + Clarabel; returns q̇ (7,) [rad/s].

    Raises:
        IKSolveError: the solver failed or did not report an optimal solution.
    """
    x = cp.Variable(problem.c.shape[0])
    H = 0.5 * (problem.H + problem.H.T)
    cost = 0.5 * cp.quad_form(x, cp.psd_wrap(H)) + problem.c @ x
    qp = cp.Problem(cp.Minimize(cost), [x >= problem.lower, x <= problem.upper])
    try:
        qp.solve(solver=cp.CLARABEL, **_CLARABEL_OPTIONS)
    except cp.error.SolverError as exc:
        raise IKSolveError(f"cvxpy/Clarabel failed: {exc}", status="solver_error", problem=problem) from exc
    if qp.status != cp.OPTIMAL or x.value is None:
        raise IKSolveError(f"cvxpy/Clarabel status {qp.status!r}, expected 'optimal'", status=str(qp.status), problem=problem)
    return np.clip(np.asarray(x.value, dtype=float), problem.lower, problem.upper)
