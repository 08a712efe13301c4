"""Line features from a laser scan against the map's dominating lines (paper §III-E, Fig. 3).

Pure math. For one map line: wide validation gate around its predicted position →
Range Weighted Hough Transform (ref. [21]) → narrow gate around the Hough line →
least-squares fit (ρ, α) with covariance (ref. [22]). Lines are in normal form:
the points p with p · (cos α, sin α) = ρ, ρ ≥ 0.

Frames: the map lines are in the world; scan points and the extracted features are
in the platform frame (the laser mount offset is applied when the points are made).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_angle

from .exceptions import MapError, ScanError


class MapLine(NamedTuple):
    """A wall of the map: segment start/end (2,) [m] and its normal form (rho [m], alpha [rad]) in the world."""

    start: np.ndarray
    end: np.ndarray
    rho: float
    alpha: float


def map_lines_from_segments(segments: np.ndarray, min_length: float = 0.05) -> list[MapLine]:
    """Map lines from wall segments (M, 2, 2). Raises MapError when a wall is degenerate or none is given."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    if seg.shape[0] == 0:
        raise MapError("the map has no walls: localization needs at least one dominating line")
    lines = []
    for i, (a, b) in enumerate(seg):
        e = b - a
        length = float(np.hypot(*e))
        if length < min_length:
            raise MapError(f"wall {i} is {length:.3f} m long, expected at least {min_length} m")
        n = np.array([-e[1], e[0]]) / length
        rho = float(a @ n)
        if rho < 0.0:
            n, rho = -n, -rho
        lines.append(MapLine(a.copy(), b.copy(), rho, math.atan2(n[1], n[0])))
    return lines


def predict_line(pose: np.ndarray, line: MapLine) -> tuple[np.ndarray, np.ndarray]:
    """Expected feature z = (ρ, α) of a map line seen from pose (3,) in the platform frame, and H = dz/dpose (2, 3).

    (R p + t) · n_w = ρ_w  ⇒  ρ = ρ_w − x cos α_w − y sin α_w, α = α_w − θ, flipped to keep ρ ≥ 0.
    """
    x, y, th = (float(v) for v in pose)
    ca, sa = math.cos(line.alpha), math.sin(line.alpha)
    rho = line.rho - x * ca - y * sa
    alpha = line.alpha - th
    H = np.array([[-ca, -sa, 0.0], [0.0, 0.0, -1.0]])
    if rho < 0.0:
        rho, alpha = -rho, alpha + math.pi
        H[0] = -H[0]
    return np.array([rho, float(wrap_angle(alpha))]), H


class ScanPoints(NamedTuple):
    """Valid returns of a scan: xy (P, 2) in the platform frame [m], ranges (P,) [m], beam (P,) indices."""

    xy: np.ndarray
    ranges: np.ndarray
    beam: np.ndarray


def scan_points(
    ranges: np.ndarray, angle_min: float, angle_increment: float, range_max: float, mount_xy: np.ndarray
) -> ScanPoints:
    """Scan returns in the platform frame. Beams at range_max (no return), non-finite or ≤ 0 are dropped.

    Raises ScanError for an empty or non-1-D ranges array or a non-positive increment.
    """
    r = np.asarray(ranges, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ScanError(f"ranges must be a non-empty 1-D array, got shape {r.shape}")
    if not angle_increment > 0.0:
        raise ScanError(f"angle_increment must be > 0 (beams right to left), got {angle_increment}")
    # A return within half a centimetre of range_max is a no-return (the sensor reports range_max).
    keep = np.isfinite(r) & (r > 0.0) & (r < range_max - 0.005)
    idx = np.nonzero(keep)[0]
    a = angle_min + angle_increment * idx
    rr = r[idx]
    xy = np.asarray(mount_xy, dtype=float)[None, :2] + rr[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
    return ScanPoints(xy, rr, idx)


@dataclass(frozen=True)
class ExtractionParams:
    """Gate sizes and fit settings of the feature extraction (values and reasons in docs/localization.md).

    wide_base [m]: half-width of the wide gate with a perfectly known pose (sensor noise + wall texture).
    wide_sigmas: the wide gate adds this many standard deviations of the point's predicted position.
    wide_max [m]: upper bound of the wide gate half-width (a lost filter must not gate the whole room).
    corner_trim [m]: points projecting within this of a wall's ends are not used (corners).
    hough_alpha_step [rad], hough_rho_step [m]: RWHT accumulator resolution.
    hough_alpha_min [rad]: smallest half-width of the RWHT angle window.
    narrow_width [m]: half-width of the narrow gate around the Hough line.
    min_points: fewer points in the narrow gate → no feature.
    min_length [m]: the narrow-gate points must span at least this along the line.
    range_sigma [m]: lower bound for the residual standard deviation of the fit (a lucky, too-straight
        handful of points must not claim millimetre-free precision).
    rho_var_floor [m²], alpha_var_floor [rad²]: added to the fit covariance for errors shared by all
        points of one line (range bias, mount calibration, wall flatness), which averaging cannot remove.
    """

    wide_base: float = 0.10
    wide_sigmas: float = 3.0
    wide_max: float = 1.0
    corner_trim: float = 0.10
    hough_alpha_step: float = math.radians(0.5)
    hough_rho_step: float = 0.02
    hough_alpha_min: float = math.radians(2.0)
    narrow_width: float = 0.05
    min_points: int = 8
    min_length: float = 0.30
    range_sigma: float = 0.002
    rho_var_floor: float = 0.0005**2
    alpha_var_floor: float = math.radians(0.02) ** 2


class LineFit(NamedTuple):
    """Least-squares line in the platform frame: rho [m], alpha [rad], cov (2, 2) of (ρ, α), n points, rms residual [m]."""

    rho: float
    alpha: float
    cov: np.ndarray
    n: int
    rms: float


class LineExtraction(NamedTuple):
    """Outcome of extracting one map line from a scan.

    fit: the feature, or None; reason: "ok" or why not ("few_wide", "few_narrow", "short").
    wide_count, narrow_count: points through each gate; wide_gate [m]: largest wide-gate half-width used.
    hough: (ρ, α) of the RWHT peak, or None.
    used: indices (into the ScanPoints) of the points the fit used, empty when none.
    """

    fit: LineFit | None
    reason: str
    wide_count: int
    narrow_count: int
    wide_gate: float
    hough: tuple[float, float] | None
    used: np.ndarray = np.zeros(0, dtype=np.int64)


def wide_gate(
    points: ScanPoints, pose: np.ndarray, cov: np.ndarray, line: MapLine, params: ExtractionParams
) -> tuple[np.ndarray, float]:
    """Mask (P,) of points that might belong to the map line, and the largest gate half-width used [m].

    Each point's signed distance d to the map line, put in the world with the predicted pose,
    has variance J P Jᵀ with J = dd/dpose; the gate is wide_base + wide_sigmas·σ_d, at most wide_max.
    The point must also project onto the wall segment, away from its ends by corner_trim.
    """
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    px, py = points.xy[:, 0], points.xy[:, 1]
    qx, qy = x + c * px - s * py, y + s * px + c * py
    n = np.array([math.cos(line.alpha), math.sin(line.alpha)])
    d = qx * n[0] + qy * n[1] - line.rho
    # dd/dθ = (dR/dθ p) · n
    j_th = (-s * px - c * py) * n[0] + (c * px - s * py) * n[1]
    var_d = n @ cov[:2, :2] @ n + 2.0 * j_th * (n @ cov[:2, 2]) + j_th**2 * cov[2, 2]
    gate = np.minimum(params.wide_base + params.wide_sigmas * np.sqrt(np.maximum(var_d, 0.0)), params.wide_max)
    e = line.end - line.start
    length = float(np.hypot(*e))
    along = ((qx - line.start[0]) * e[0] + (qy - line.start[1]) * e[1]) / length
    # Points within corner_trim of a wall's end are left out: at a corner the other wall's
    # points lie inside any gate and pull the fit (a bias of about a millimetre otherwise).
    inside = (along >= params.corner_trim) & (along <= length - params.corner_trim)
    mask = (np.abs(d) <= gate) & inside
    return mask, float(gate[mask].max()) if mask.any() else float(params.wide_base)


def range_weighted_hough(
    xy: np.ndarray,
    ranges: np.ndarray,
    alpha_center: float,
    alpha_half: float,
    rho_center: float,
    rho_half: float,
    alpha_step: float,
    rho_step: float,
) -> tuple[float, float, float]:
    """Range Weighted Hough Transform (ref. [21]) in a window around a predicted line.

    Every point votes for each α bin at ρ = p · (cos α, sin α) with weight equal to its range,
    which undoes the 1/r thinning of points along a wall seen by a fixed angular step.
    Returns (ρ, α, peak score) at the accumulator maximum (bin centres).
    """
    n_a = max(1, int(math.ceil(2 * alpha_half / alpha_step)) + 1)
    n_r = max(1, int(math.ceil(2 * rho_half / rho_step)) + 1)
    alphas = alpha_center + (np.arange(n_a) - (n_a - 1) / 2.0) * alpha_step
    rho0 = rho_center - (n_r - 1) / 2.0 * rho_step
    rho = xy[:, 0:1] * np.cos(alphas)[None, :] + xy[:, 1:2] * np.sin(alphas)[None, :]  # (P, A)
    bins = np.rint((rho - rho0) / rho_step).astype(np.int64)
    ok = (bins >= 0) & (bins < n_r)
    flat = (np.arange(n_a)[None, :] * n_r + bins)[ok]
    weights = np.broadcast_to(ranges[:, None], rho.shape)[ok]
    acc = np.bincount(flat, weights=weights, minlength=n_a * n_r)
    best = int(np.argmax(acc))
    ia, ir = divmod(best, n_r)
    return rho0 + ir * rho_step, float(alphas[ia]), float(acc[best])


def narrow_gate(xy: np.ndarray, rho: float, alpha: float, width: float) -> np.ndarray:
    """Mask of points within width [m] of the line (ρ, α)."""
    d = xy[:, 0] * math.cos(alpha) + xy[:, 1] * math.sin(alpha) - rho
    return np.abs(d) <= width


def fit_line_lsq(xy: np.ndarray, range_sigma: float) -> LineFit:
    """Total least-squares line (ρ, α) through points (P, 2) with its covariance (ref. [22]).

    α minimises the sum of squared perpendicular distances:
    α = ½ atan2(−2 S_xy, S_yy − S_xx) on centred sums, ρ = x̄ cos α + ȳ sin α.
    Covariance, the simple estimate of the paper (§III-E): with perpendicular noise σ² per point,
    the offset at the centroid has var σ²/n and the angle var σ²/S_tt (S_tt the spread along the
    line); ρ moves with α by t_c, the centroid's coordinate along the line:
    var ρ = σ²/n + t_c² σ²/S_tt, cov(ρ, α) = t_c σ²/S_tt.
    σ² is the larger of range_sigma² and the residual variance.
    """
    n = xy.shape[0]
    if n < 3:
        raise ScanError(f"a line fit needs at least 3 points, got {n}")
    mean = xy.mean(axis=0)
    dxy = xy - mean
    sxx, syy, sxy = float(dxy[:, 0] @ dxy[:, 0]), float(dxy[:, 1] @ dxy[:, 1]), float(dxy[:, 0] @ dxy[:, 1])
    alpha = 0.5 * math.atan2(-2.0 * sxy, syy - sxx)
    ca, sa = math.cos(alpha), math.sin(alpha)
    rho = float(mean[0] * ca + mean[1] * sa)
    if rho < 0.0:
        rho, alpha = -rho, alpha + math.pi
        ca, sa = -ca, -sa
    resid = dxy[:, 0] * ca + dxy[:, 1] * sa
    t = dxy[:, 0] * -sa + dxy[:, 1] * ca
    s_tt = max(float(t @ t), 1e-12)
    sigma2 = max(range_sigma**2, float(resid @ resid) / max(n - 2, 1))
    t_c = float(mean[0] * -sa + mean[1] * ca)
    var_a = sigma2 / s_tt
    cov = np.array([[sigma2 / n + t_c**2 * var_a, t_c * var_a], [t_c * var_a, var_a]])
    return LineFit(rho, float(wrap_angle(alpha)), cov, n, math.sqrt(float(resid @ resid) / n))


def extract_line(
    points: ScanPoints, pose: np.ndarray, cov: np.ndarray, line: MapLine, params: ExtractionParams
) -> LineExtraction:
    """The four extraction stages of Fig. 3 for one map line; the fit's (ρ, α) faces the prediction."""
    mask, gate = wide_gate(points, pose, cov, line, params)
    n_wide = int(mask.sum())
    if n_wide < params.min_points:
        return LineExtraction(None, "few_wide", n_wide, 0, gate, None)
    xy, rr = points.xy[mask], points.ranges[mask]
    z_pred, H = predict_line(pose, line)
    sigma_th = math.sqrt(max(float(cov[2, 2]), 0.0))
    alpha_half = min(max(params.wide_sigmas * sigma_th + params.hough_alpha_step, params.hough_alpha_min), math.radians(30.0))
    rho_h, alpha_h, _ = range_weighted_hough(
        xy, rr, float(z_pred[1]), alpha_half, float(z_pred[0]), gate, params.hough_alpha_step, params.hough_rho_step
    )
    close = narrow_gate(xy, rho_h, alpha_h, params.narrow_width)
    n_narrow = int(close.sum())
    if n_narrow < params.min_points:
        return LineExtraction(None, "few_narrow", n_wide, n_narrow, gate, (rho_h, alpha_h))
    pts = xy[close]
    direction = np.array([-math.sin(alpha_h), math.cos(alpha_h)])
    along = pts @ direction
    if float(along.max() - along.min()) < params.min_length:
        return LineExtraction(None, "short", n_wide, n_narrow, gate, (rho_h, alpha_h))
    fit = fit_line_lsq(pts, params.range_sigma)
    rho, alpha, fit_cov = fit.rho, fit.alpha, fit.cov
    if math.cos(alpha - z_pred[1]) < 0.0:  # same line, opposite normal: face the prediction
        rho, alpha = -rho, float(wrap_angle(alpha + math.pi))
        fit_cov = fit_cov * np.array([[1.0, -1.0], [-1.0, 1.0]])  # Jacobian diag(-1, 1)
    floor = np.diag([params.rho_var_floor, params.alpha_var_floor])
    fit = LineFit(rho, alpha, fit_cov + floor, fit.n, fit.rms)
    used = np.nonzero(mask)[0][close]
    return LineExtraction(fit, "ok", n_wide, n_narrow, gate, (rho_h, alpha_h), used)
