"""Upper level: Mobile, Manipulator Acquisition and Manipulator Retract (Eq. 1–2, 4–7).

Behaviour order used by ``toplevel_competition``: ``MOBILE, ACQUISITION, RETRACT`` = 0, 1, 2.
The weights themselves evolve by Eq. 3 (``shared.dynamics.competitive.integrate_competition``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shared.dynamics.exceptions import ShapeError
from shared.dynamics.params import TopLevelParams

MOBILE, ACQUISITION, RETRACT = 0, 1, 2


def mobile_advantage(d_tar: float, p: TopLevelParams) -> float:
    """Eq. 4: alpha_mobile = tanh(k_alpha_mobile (d_tar - d_threshold_mobile))."""
    return math.tanh(p.k_alpha_mobile * (d_tar - p.d_threshold_mobile))


def acquisition_advantage(d_tar: float, p: TopLevelParams) -> float:
    """Eq. 5: alpha_acquisition = -tanh(k_alpha_manip (d_tar - d_threshold_manip))."""
    return -math.tanh(p.k_alpha_manip * (d_tar - p.d_threshold_manip))


def retract_advantage(d_tar: float, p: TopLevelParams) -> float:
    """Eq. 6: alpha_retract = -alpha_acquisition."""
    return -acquisition_advantage(d_tar, p)


def retract_mobile_interaction(q_cur, q_home, p: TopLevelParams) -> float:
    """Eq. 7: gamma_retract,mobile = s/2 (1 + tanh(k_gamma (|q_cur - q_home| - epsilon_q))).

    s = ``p.gamma_retract_scale`` (2 by default, 1 in the paper), see TopLevelParams.
    """
    dq = np.asarray(q_cur, dtype=float) - np.asarray(q_home, dtype=float)
    return p.gamma_retract_scale * 0.5 * (1.0 + math.tanh(p.k_gamma_retract * (float(np.linalg.norm(dq)) - p.epsilon_q)))


class TopLevelCompetition(NamedTuple):
    """alpha (3,) in order MOBILE, ACQUISITION, RETRACT; gamma (3, 3), gamma[j, b] = j upon b."""

    alpha: np.ndarray
    gamma: np.ndarray


def toplevel_competition(d_tar: float, q_cur, q_home, p: TopLevelParams) -> TopLevelCompetition:
    """Advantages (Eq. 4–6) and interactions (Eq. 7; all others 0, Section II-A) of the upper level.

    d_tar [m]: distance from the platform to its target; q_cur, q_home (7,) [rad].
    """
    alpha = np.array([mobile_advantage(d_tar, p), acquisition_advantage(d_tar, p), retract_advantage(d_tar, p)])
    gamma = np.zeros((3, 3))
    gamma[RETRACT, MOBILE] = retract_mobile_interaction(q_cur, q_home, p)
    return TopLevelCompetition(alpha, gamma)


RETRACT_ESTABLISHED = 0.8  # w_retract from which Eq. 7's inhibition holds Mobile off by itself


def hold_mobile_until_retract(alpha, gamma, w, p: TopLevelParams) -> np.ndarray:
    """Eq. 4's advantage held at its value at the target while Retract is still rising.

    Eq. 7 makes Retract inhibit Mobile while the arm is away from home, by γ w_retract²: it acts
    only once Retract's weight has grown. When a new far target makes both rise at once (the
    transport after a grasp, the next task after a place), both start from the noise level and the
    one that happens to start larger wins the race: Mobile reached 0.9 before Retract reached 0.3,
    and the base drove off with the arm out over the table. So, while Retract is to rise (its
    advantage positive), the arm is away from home (γ over half its scale) and w_retract is under
    RETRACT_ESTABLISHED, Mobile's advantage is that at the target (negative); then Eq. 7 goes on
    as in the paper. Returns the advantages (3,), changed or not.
    """
    alpha = np.array(alpha, dtype=float)
    away = gamma[RETRACT, MOBILE] > 0.5 * p.gamma_retract_scale
    if alpha[RETRACT] > 0.0 and away and abs(float(w[RETRACT])) < RETRACT_ESTABLISHED:
        alpha[MOBILE] = mobile_advantage(0.0, p)
    return alpha


def mobile_scale(w_mobile: float) -> float:
    """Eq. 1's factor: |w_mobile| clipped to 1 (the sign of w carries no meaning)."""
    return min(1.0, abs(w_mobile))


def fuse_platform_motion(w_mobile: float, v: float, yaw_rate: float) -> tuple[float, float]:
    """Eq. 1: u_mobile = w_mobile u_platform, applied to the body velocity (v, yaw rate).

    The wheel speeds are linear in the body velocity, so scaling it scales
    (u_left, u_right) exactly as the paper writes Eq. 1.
    """
    s = mobile_scale(w_mobile)
    return s * v, s * yaw_rate


def fuse_joint_velocities(w_acquisition: float, qd_acquisition, w_retract: float, qd_retract) -> np.ndarray:
    """Eq. 2: qd = w_acq qd_acq + w_retract qd_retract (|w|, clipped to 1), shape (7,)."""
    qa = np.asarray(qd_acquisition, dtype=float)
    qr = np.asarray(qd_retract, dtype=float)
    if qa.shape != qr.shape:
        raise ShapeError(f"joint velocities must have one shape, got {qa.shape} and {qr.shape}")
    return min(1.0, abs(w_acquisition)) * qa + min(1.0, abs(w_retract)) * qr
