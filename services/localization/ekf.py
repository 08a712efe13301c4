"""EKF measurement update with one line feature and a Mahalanobis outlier gate (paper §III-E, ref. [20]).

Pure math: arrays in, arrays and small typed results out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_angle

from .lines import MapLine, predict_line

CHI2_2DOF_99 = 9.2103  # 99 % quantile of chi-square with 2 degrees of freedom


class LineUpdate(NamedTuple):
    """Result of one line update.

    mean (3,), cov (3, 3): the posterior (the prior itself when rejected).
    innovation (2,) [m, rad]: z − h(x); S (2, 2): its covariance; mahalanobis2: νᵀ S⁻¹ ν.
    accepted: passed the gate and was applied.
    """

    mean: np.ndarray
    cov: np.ndarray
    innovation: np.ndarray
    S: np.ndarray
    mahalanobis2: float
    accepted: bool


def update_with_line(
    mean: np.ndarray,
    cov: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    line: MapLine,
    gate_chi2: float = CHI2_2DOF_99,
) -> LineUpdate:
    """EKF update of the pose with the observed line z = (ρ, α) of covariance R against a map line.

    ν = z − h(x) (angle wrapped), S = H P Hᵀ + R, K = P Hᵀ S⁻¹; rejected when νᵀ S⁻¹ ν > gate_chi2.
    Joseph form keeps the covariance symmetric positive definite.
    """
    z_pred, H = predict_line(mean, line)
    nu = np.array([z[0] - z_pred[0], float(wrap_angle(z[1] - z_pred[1]))])
    S = H @ cov @ H.T + R
    S_inv = np.linalg.inv(S)
    d2 = float(nu @ S_inv @ nu)
    if not np.isfinite(d2) or d2 > gate_chi2:
        return LineUpdate(mean, cov, nu, S, d2, False)
    K = cov @ H.T @ S_inv
    new_mean = mean + K @ nu
    new_mean[2] = float(wrap_angle(new_mean[2]))
    I_KH = np.eye(3) - K @ H
    new_cov = I_KH @ cov @ I_KH.T + K @ R @ K.T
    return LineUpdate(new_mean, 0.5 * (new_cov + new_cov.T), nu, S, d2, True)
