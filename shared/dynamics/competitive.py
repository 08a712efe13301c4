"""Competitive dynamics between behaviours, Eq. 3 (Large, Christensen & Bajcsy; tau_b as Althaus).

    tau_b dw_b/dt = alpha_b (w_b - w_b^3) - sum_{b' != b} gamma_{b',b} w_{b'}^2 w_b + noise

Conventions (public API):

* ``w``, ``alpha``: shape (n,), any n >= 1.
* ``gamma``: shape (n, n); ``gamma[j, b]`` is the interaction *of* behaviour j *upon* b
  (the paper's gamma_{j,b}); the diagonal is ignored.
* ``tau``: a scalar or shape (n,), seconds.

Integration scheme (``integrate_competition``): the step ``dt`` is cut into sub-steps of at
most ``min(max_substep, tau/10)`` (one step suffices, and is taken, when no behaviour is coupled
or no weight moves more than 0.01 in dt <= max_substep). In each sub-step every w_b is advanced with the *exact* solution of its
own equation with the other weights frozen (Jacobi splitting). Frozen, Eq. 3 is the
Bernoulli equation  tau dw/dt = a w - alpha w^3,  a = alpha - sum gamma w'^2,  whose solution is

    w(h) = w0 / sqrt(E + w0^2 (alpha/tau) (1 - E)/k),  k = a/tau,  E = exp(-2 k h).

It never overshoots a fixed point, so the scheme is stable for any dt (10 Hz ... 1 kHz and
beyond); the sub-steps only keep the coupling between behaviours accurate. Noise is added as an
Euler–Maruyama increment ``noise_std * sqrt(h) * N(0, 1)`` after each sub-step, and w is clipped
to [-1, 1] (only reachable through noise or gamma < 0). A finite-time blow-up of the frozen
equation (alpha < 0 < a) saturates at +-1.
"""

from __future__ import annotations

import math

import numpy as np

from shared.dynamics.exceptions import DynamicsError, ShapeError

_SUBSTEP_PER_TAU = 0.1  # sub-steps of at most tau/10 keep the splitting error of the coupling ~1e-2
_SINGLE_STEP_CHANGE = 0.01  # no weight moves more than this in the step: no sub-steps needed
_MAX_EXPONENT = 60.0  # exp(60) ~ 1e26: w is then ~1e-13 of w0, far below anything meaningful


def _as_lists(w, alpha, gamma, tau):
    """Validate and turn the inputs into Python lists (n is small; lists beat numpy here)."""
    w = np.asarray(w, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    gamma = np.asarray(gamma, dtype=float)
    n = w.shape[0] if w.ndim == 1 else -1
    if w.ndim != 1 or alpha.shape != (n,) or gamma.shape != (n, n):
        raise ShapeError(
            f"competition expects w (n,), alpha (n,), gamma (n, n); got {w.shape}, {alpha.shape}, {gamma.shape}"
        )
    w, alpha, gamma = w.tolist(), alpha.tolist(), gamma.tolist()
    tau = [float(tau)] * n if isinstance(tau, float) or np.ndim(tau) == 0 else np.asarray(tau, dtype=float).reshape(n).tolist()
    isfinite = math.isfinite
    if not (all(map(isfinite, w)) and all(map(isfinite, alpha)) and all(isfinite(g) for row in gamma for g in row)):
        raise DynamicsError("competition inputs must be finite (w, alpha, gamma)")
    if not all(math.isfinite(t) and t > 0.0 for t in tau):
        raise DynamicsError(f"tau must be finite and > 0, got {tau}")
    return w, alpha, gamma, tau


def competitive_rates(w, alpha, gamma, tau) -> np.ndarray:
    """Deterministic right-hand side dw/dt of Eq. 3 (no noise), shape (n,)."""
    w, alpha, gamma, tau = _as_lists(w, alpha, gamma, tau)
    n = len(w)
    out = np.empty(n)
    for b in range(n):
        a = alpha[b] - sum(gamma[j][b] * w[j] * w[j] for j in range(n) if j != b)
        out[b] = (a * w[b] - alpha[b] * w[b] ** 3) / tau[b]
    return out


def _sweep(w: list, alpha: list, others: list, inv_tau: list, h: float) -> list:
    """Every w_b advanced by h with the exact solution of its equation, the others frozen."""
    exp, expm1, sqrt = math.exp, math.expm1, math.sqrt
    new = []
    for b, w0 in enumerate(w):
        if w0 == 0.0:
            new.append(0.0)
            continue
        a = alpha[b]
        for j, g in others[b]:
            a -= g * w[j] * w[j]
        # exact solution of tau dw/dt = a w - alpha w^3 over h (see module docstring)
        k = a * inv_tau[b]
        x = -2.0 * k * h
        if x > _MAX_EXPONENT:
            x = _MAX_EXPONENT
        gk = -expm1(x) / k if abs(x) > 1e-12 else 2.0 * h
        denom = exp(x) + w0 * w0 * alpha[b] * inv_tau[b] * gk
        # denom <= 0: finite-time blow-up of the frozen system, saturate
        new.append(w0 / sqrt(denom) if denom > 0.0 else (1.0 if w0 > 0.0 else -1.0))
    return new


def integrate_competition(w, alpha, gamma, tau, dt: float, *, max_substep: float = 0.05,
                          noise_std: float = 0.0, rng: np.random.Generator | None = None,
                          w_floor: float = 0.0) -> np.ndarray:
    """Advance the weights of Eq. 3 by dt [s]; returns a new array (n,) with every w in [-1, 1].

    Raises:
        ShapeError: shapes do not match (n,), (n,), (n, n).
        DynamicsError: non-finite input, tau <= 0, dt < 0 or not finite.

    ``w_floor`` (default 0: plain Eq. 3) keeps |w| >= w_floor after the step, so a behaviour
    switched off for a long time can come back within a few tau instead of climbing out of 1e-10.
    Noise needs a seeded ``rng`` (numpy Generator); with ``rng=None`` the step is deterministic.
    """
    w, alpha, gamma, tau = _as_lists(w, alpha, gamma, tau)
    if not (math.isfinite(dt) and dt >= 0.0):
        raise DynamicsError(f"dt must be finite and >= 0, got {dt}")
    if not max_substep > 0.0:
        raise DynamicsError(f"max_substep must be > 0, got {max_substep}")
    n = len(w)
    w = [min(1.0, max(-1.0, x)) for x in w]
    if dt == 0.0:
        return np.array(w)
    inv_tau = [1.0 / t for t in tau]
    others = [[(j, gamma[j][b]) for j in range(n) if j != b and gamma[j][b] != 0.0] for b in range(n)]

    # One exact step is exact when nothing couples, and accurate when the coupled weights barely
    # move; otherwise sub-steps of at most min(max_substep, tau/10).
    single = _sweep(w, alpha, others, inv_tau, dt)
    coupled = [b for b in range(n) if others[b]]
    if dt <= max_substep and (not coupled or max(abs(single[j] - w[j]) for j in range(n)) <= _SINGLE_STEP_CHANGE):
        steps = 1
    else:
        h_max = min(max_substep, _SUBSTEP_PER_TAU * min(tau))
        steps = max(1, math.ceil(dt / h_max - 1e-9))
    h = dt / steps
    noise_scale = noise_std * math.sqrt(h) if rng is not None else 0.0
    kicks = rng.standard_normal((steps, n)).tolist() if noise_scale > 0.0 and rng is not None else None
    for step in range(steps):
        new = single if steps == 1 else _sweep(w, alpha, others, inv_tau, h)
        if kicks is not None:
            new = [x + noise_scale * e for x, e in zip(new, kicks[step])]
        w = [1.0 if x > 1.0 else (-1.0 if x < -1.0 else x) for x in new]
    if w_floor > 0.0:
        w = [x if abs(x) >= w_floor else (w_floor if x >= 0.0 else -w_floor) for x in w]
    return np.array(w)
