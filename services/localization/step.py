"""One localization step: odometry prediction, then line updates; tracking status. Pure.

``localize_step(state, odom, scan, lines, params) -> (state, report)`` is what the service
calls every tick, and what the tests drive without a network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from shared.robot import LASER_MOUNT

from .ekf import CHI2_2DOF_99, update_with_line
from .exceptions import LocalizationSettingsError
from .lines import ExtractionParams, MapLine, extract_line, scan_points
from .odometry import DISTANCE_WRAP_SPAN, MotionNoise, predict_pose, wheel_increment

RMP_WHEEL_SPEED_MAX = 3.6  # m/s, a little above the RMP200's 3.54 m/s top speed (docs/protocols.md)


@dataclass(frozen=True)
class LocalizerParams:
    """Settings of the filter (values and reasons in docs/localization.md).

    inflate_after_gated: a line found cleanly but rejected by the Mahalanobis gate this many scans in a
        row means the filter is over-confident (e.g. an initial error beyond the initial covariance):
        the covariance is multiplied by inflate_factor so the gate opens again.
    odom_wrap_span [m]: distance of one wrap of the base's int32 wheel counters (RMP200 scale).
    lost_after_scans: this many consecutive scans without a matched line → not tracking.
    lost_position_std [m], lost_heading_std [rad]: a larger standard deviation → not tracking.
    """

    noise: MotionNoise = MotionNoise()
    extraction: ExtractionParams = ExtractionParams()
    gate_chi2: float = CHI2_2DOF_99
    inflate_after_gated: int = 5
    inflate_factor: float = 2.0
    lost_after_scans: int = 20
    odom_wrap_span: float = DISTANCE_WRAP_SPAN
    lost_position_std: float = 0.5
    lost_heading_std: float = math.radians(10.0)


class OdomReading(NamedTuple):
    """Integrated wheel distances (2,) [m] (left, right), wheel speeds (2,) [m/s] and the step dt [s]."""

    dist: np.ndarray
    speed: np.ndarray
    dt: float


class ScanReading(NamedTuple):
    """A laser scan as on sensor/scan: ranges (N,) right to left [m], angle_min/increment [rad], range_max [m]."""

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_max: float


@dataclass
class LocalizerState:
    """Filter state: mean (3,) [x, y, theta], cov (3, 3), the last wheel reading, scans since a line matched."""

    mean: np.ndarray
    cov: np.ndarray
    last_dist: np.ndarray | None = None
    scans_without_match: int = 0
    tracking: bool = True
    counters: dict = field(default_factory=dict)
    gated_streak: dict = field(default_factory=dict)  # map line index -> scans in a row it was gated


class LineReport(NamedTuple):
    """Per map line: index, reason ("ok", "few_wide", "few_narrow", "short", "gated"), gate counts and sizes,
    innovation (2,) or None, mahalanobis2 or None."""

    index: int  # type: ignore[assignment]  # the map line's index, shadowing tuple.index
    reason: str
    wide_count: int
    narrow_count: int
    wide_gate: float
    innovation: np.ndarray | None
    mahalanobis2: float | None


class StepReport(NamedTuple):
    """What a step did: odometry status, lines matched, per-line reports, tracking flag, covariance inflated."""

    odom_status: str
    lines_matched: int
    lines: list[LineReport]
    tracking: bool
    inflated: bool = False


def initial_state(pose: np.ndarray, std: np.ndarray) -> LocalizerState:
    """Filter state at pose (3,) with diagonal standard deviations std (3,) [m, m, rad]."""
    pose = np.asarray(pose, dtype=float).reshape(-1)
    std = np.asarray(std, dtype=float).reshape(-1)
    if pose.shape != (3,) or std.shape != (3,) or not np.all(np.isfinite(pose)):
        raise LocalizationSettingsError(f"initial pose and std must be 3 finite values, got {pose} and {std}")
    if np.any(std <= 0.0):
        raise LocalizationSettingsError(f"initial standard deviations must be > 0, got {std}")
    return LocalizerState(pose.copy(), np.diag(std**2))


def localize_step(
    state: LocalizerState,
    odom: OdomReading | None,
    scan: ScanReading | None,
    lines: list[MapLine],
    params: LocalizerParams,
) -> tuple[LocalizerState, StepReport]:
    """Predict with odom (if any), update with the lines found in scan (if any). Returns a new state."""
    mean, cov = state.mean.copy(), state.cov.copy()
    last = state.last_dist
    odom_status = "missing"
    if odom is not None:
        dist = np.asarray(odom.dist, dtype=float)
        max_step = RMP_WHEEL_SPEED_MAX * odom.dt + 0.02
        inc = wheel_increment(last, dist, np.asarray(odom.speed, dtype=float) * odom.dt, max_step, params.odom_wrap_span)
        mean, cov = predict_pose(mean, cov, inc, params.noise, odom.dt)
        last, odom_status = dist.copy(), inc.status

    reports: list[LineReport] = []
    matched = 0
    scans_without = state.scans_without_match
    streak = dict(state.gated_streak)
    inflated = False
    if scan is not None:
        pts = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_max, np.array(LASER_MOUNT[:2]))
        extractions = [extract_line(pts, mean, cov, line, params.extraction) for line in lines]
        for i, (line, ex) in enumerate(zip(lines, extractions)):
            if ex.fit is None:
                reports.append(LineReport(i, ex.reason, ex.wide_count, ex.narrow_count, ex.wide_gate, None, None))
                continue
            up = update_with_line(mean, cov, np.array([ex.fit.rho, ex.fit.alpha]), ex.fit.cov, line, params.gate_chi2)
            reason = "ok" if up.accepted else "gated"
            reports.append(
                LineReport(i, reason, ex.wide_count, ex.narrow_count, ex.wide_gate, up.innovation, up.mahalanobis2)
            )
            if up.accepted:
                mean, cov = up.mean, up.cov
                matched += 1
                streak.pop(i, None)
            else:
                streak[i] = streak.get(i, 0) + 1
        for i in range(len(lines)):
            if extractions[i].fit is None:
                streak.pop(i, None)
        if streak and max(streak.values()) >= params.inflate_after_gated:
            cov = cov * params.inflate_factor
            streak, inflated = {}, True
        scans_without = 0 if matched else scans_without + 1

    counters = dict(state.counters)
    if odom_status in ("wrap", "reset", "jump"):
        counters[f"odom_{odom_status}"] = counters.get(f"odom_{odom_status}", 0) + 1
    if inflated:
        counters["cov_inflated"] = counters.get("cov_inflated", 0) + 1
    tracking = (
        scans_without < params.lost_after_scans
        and math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)) <= params.lost_position_std
        and math.sqrt(max(float(cov[2, 2]), 0.0)) <= params.lost_heading_std
    )
    new_state = LocalizerState(mean, cov, last, scans_without, tracking, counters, streak)
    return new_state, StepReport(odom_status, matched, reports, tracking, inflated)
