"""Fast path: an active-set solver for the small box QP, in numpy.

For 7 variables and a positive definite H an active-set method finishes in a
handful of 7×7 solves and returns the exact optimum (to rounding), which is
faster than an interior-point solver (docs/arm.md, tests/bench/bench_arm.py).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from shared.ik.exceptions import IKSolveError
from shared.ik.problem import IKProblem

_PDAS_ITERATIONS = 10  # it settles in 2-4 when it settles at all
_MAX_ITERATIONS = 60  # each iteration adds or drops one bound; 7 variables need far fewer
_TOL = 1e-12


def spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for symmetric positive definite A by Cholesky (LAPACK dposv).

    A fifth of the cost of ``np.linalg.solve`` at 7×7, and it notices when A is
    not positive definite. Raises ``np.linalg.LinAlgError`` then.
    """
    _, x, info = lapack.dposv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"dposv info {info}: matrix not positive definite" if info > 0 else f"dposv info {info}")
    return x


def _pdas(H, c, lower, upper, pinned, x):
    """Primal-dual active set (Hintermüller, Ito, Kunisch 2003); None when it does not settle.

    One 7×7 solve per iteration and usually 2-3 iterations, but it can cycle
    when H is far from an M-matrix, hence the bounded loop and the fallback.
    """
    # x is the unconstrained optimum on entry, where the gradient g is zero.
    act_lo = (x <= lower) | pinned
    act_up = (x >= upper) & ~act_lo
    for _ in range(_PDAS_ITERATIONS):
        x = np.where(act_lo, lower, np.where(act_up, upper, 0.0))
        free = ~(act_lo | act_up)
        if free.any():
            H_free = H[free]
            rhs = -(c[free] + H_free @ x)  # x is zero on the free joints here
            x[free] = spd_solve(H_free[:, free], rhs)
        g = H @ x + c
        new_lo = (x - g < lower) | pinned
        new_up = (x - g > upper) & ~new_lo
        if (new_lo == act_lo).all() and (new_up == act_up).all():
            return x
        act_lo, act_up = new_lo, new_up
    return None


def _primal_active_set(H, c, lower, upper, pinned, x):
    """Primal active set from a feasible start: always converges for positive definite H."""
    n = c.shape[0]
    at_lower = (x <= lower) & ~pinned
    at_upper = (x >= upper) & ~pinned & ~at_lower
    scale = 1.0 + float(np.max(np.abs(c), initial=0.0))
    for _ in range(_MAX_ITERATIONS):
        free = ~(pinned | at_lower | at_upper)
        g = H @ x + c
        step = np.zeros(n)
        if free.any():
            step[free] = -spd_solve(H[np.ix_(free, free)], g[free])
        if np.max(np.abs(step)) <= _TOL * (1.0 + float(np.max(np.abs(x)))):
            # Free optimum: a bound is right if its multiplier pushes outward.
            wrong = np.where(at_lower, -g, 0.0) + np.where(at_upper, g, 0.0)
            k = int(np.argmax(wrong))
            if wrong[k] <= 1e-12 * scale:
                return x
            at_lower[k] = at_upper[k] = False
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(step > 0.0, (upper - x) / step, np.where(step < 0.0, (lower - x) / step, np.inf))
        room[~free] = np.inf
        k = int(np.argmin(room))
        alpha = room[k]
        if alpha >= 1.0:
            x = x + step
            continue
        x = x + max(alpha, 0.0) * step
        if step[k] > 0.0:
            x[k], at_upper[k] = upper[k], True
        else:
            x[k], at_lower[k] = lower[k], True
    raise IKSolveError(f"box QP did not converge in {_MAX_ITERATIONS} iterations", status="max_iterations")


def solve_box_qp(H: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Minimise ½ xᵀHx + cᵀx subject to lower ≤ x ≤ upper (H positive definite); returns x.

    Returns the unconstrained optimum when it lies inside the box; else tries
    the primal-dual active set method from it (usually 2-3 solves; when its
    sets stop changing the KKT conditions hold by construction); if it does
    not settle, runs the primal active set method from the clipped optimum:
    Newton steps on the free variables cut at the first bound hit, releasing
    the bound with the most wrongly signed multiplier at each free optimum.

    Raises:
        IKSolveError: the box is empty, H is singular on the free variables,
            or no convergence within the iteration limit.
    """
    if (lower > upper).any():
        raise IKSolveError("box is empty: some lower bound exceeds its upper bound", status="infeasible")
    try:
        x_free = spd_solve(H, -c)
        if (x_free > lower).all() and (x_free < upper).all():
            return x_free  # the common case: no bound active
        pinned = lower >= upper  # equal bounds never move
        x = _pdas(H, c, lower, upper, pinned, x_free)
        if x is not None:
            return x
        return _primal_active_set(H, c, lower, upper, pinned, np.clip(x_free, lower, upper))
    except np.linalg.LinAlgError as exc:
        raise IKSolveError(f"Hessian is singular or not positive definite: {exc}", status="singular") from exc


def solve_ik_box(problem: IKProblem) -> np.ndarray:
    """Solve the box QP of ``problem`` with :func:`solve_box_qp`; returns q̇ (7,) [rad/s].

    Raises:
        IKSolveError: see :func:`solve_box_qp`; the problem is attached.
    """
    try:
        return solve_box_qp(problem.H, problem.c, problem.lower, problem.upper)
    except IKSolveError as exc:
        raise IKSolveError(str(exc), status=exc.status, problem=problem) from exc
