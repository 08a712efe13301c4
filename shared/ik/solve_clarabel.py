"""The IK QP through Clarabel's own API (no cvxpy canonicalisation)."""

from __future__ import annotations

import clarabel
import numpy as np
from scipy import sparse

from shared.ik.exceptions import IKSolveError
from shared.ik.problem import IKProblem

_N = 7
# Box as two nonnegative cones: [I; -I] x + s = [upper; -lower], s >= 0.
_A = sparse.csc_matrix(np.vstack([np.eye(_N), -np.eye(_N)]))
_CONES = [clarabel.NonnegativeConeT(2 * _N)]
# Upper triangle of a dense 7x7 in CSC order (column j holds rows 0..j): P is built from these
# instead of converting a dense np.triu, which cost as much as the solve itself.
_TRIU_ROWS = np.concatenate([np.arange(j + 1) for j in range(_N)])
_TRIU_COLS = np.concatenate([np.full(j + 1, j) for j in range(_N)])
_TRIU_INDPTR = np.concatenate([[0], np.cumsum(np.arange(1, _N + 1))])


def _settings() -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = 1e-11
    settings.tol_gap_rel = 1e-11
    settings.tol_feas = 1e-11
    return settings


_SETTINGS = _settings()


def solve_ik_clarabel(problem: IKProblem) -> np.ndarray:
    """Solve the box QP of ``problem`` with Clarabel directly; returns q̇ (7,) [rad/s].

    Raises:
        IKSolveError: Clarabel did not report ``Solved``.
    """
    H = problem.H
    P = sparse.csc_matrix((0.5 * (H[_TRIU_ROWS, _TRIU_COLS] + H[_TRIU_COLS, _TRIU_ROWS]), _TRIU_ROWS, _TRIU_INDPTR),
                          shape=(_N, _N))  # upper triangle of (H + Hᵀ)/2
    b = np.concatenate([problem.upper, -problem.lower])
    try:
        solution = clarabel.DefaultSolver(P, problem.c, _A, b, _CONES, _SETTINGS).solve()
    except Exception as exc:  # clarabel raises plain exceptions from Rust; wrap whatever comes
        raise IKSolveError(f"Clarabel failed: {exc}", status="solver_error", problem=problem) from exc
    status = str(solution.status)
    if status != "Solved":
        raise IKSolveError(f"Clarabel status {status!r}, expected 'Solved'", status=status, problem=problem)
    return np.clip(np.asarray(solution.x, dtype=float), problem.lower, problem.upper)
