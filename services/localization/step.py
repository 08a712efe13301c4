"""One localization step: odometry prediction, then line updates; tracking status. Pure.

``localize_step(state, odom, scan, lines, params) -> (state, report)`` is what the service
calls every tick, and what the tests drive without a network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from shared.geometry import wrap_angle
from shared.robot import LASER_MOUNT
from shared.sensor_config import SensorConfig

from . import relocalize
from .ekf import CHI2_2DOF_99, update_with_line
from .exceptions import LocalizationSettingsError
from .lines import ExtractionParams, MapLine, extract_line, predict_line, scan_points
from .odometry import DISTANCE_WRAP_SPAN, MotionNoise, predict_pose, wheel_increment
from .relocalize import DistanceField, MatchParams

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
    inflate_max_rho_std [m], inflate_max_heading_std [rad]: inflation stops when the variance along the
        direction a gated line measures reaches this (bounded inflation).
    line_lost_after: a line gated this many scans in a row is lost: no more inflation, a consistency check.
    cov_floor_xy [m], cov_floor_theta [rad]: the published covariance never claims better than the errors the
        filter cannot average away (map and laser calibration; ``for_sensors``, ``reported_cov``).
    scan_latency [s]: mean age of a scan against the odometry of its tick; the line updates use the pose then.
    nis_window, nis_quantile: mean normalised innovation squared of the last nis_window accepted lines above the
        chi-square quantile → consistency check.
    check_*: the consistency check every check_every scans: correlative matching within ±check_half_xy,
        ±check_half_heading; a pose farther than check_moved_* that puts check_inlier_gain more of the scan's
        points within check_inlier_distance of the map (at least 8 points), or fewer than check_min_inliers of
        them at the estimate → lost.
    confirm_scans: after (re)initialisation, scans with a matched line before the check that confirms tracking.
    reloc_every: scans between relocalization attempts while lost; global_after: local attempts before the
        whole map is searched. reloc_std: standard deviations of the filter after a relocalization.
    match, check_match: the correlative matcher's settings (relocalize.py) for relocalization and for the check.
    Without a map field (``localize_step(..., field=None)``) no check and no relocalization run.
    """

    noise: MotionNoise = MotionNoise()
    extraction: ExtractionParams = ExtractionParams()
    gate_chi2: float = CHI2_2DOF_99
    inflate_after_gated: int = 5
    inflate_factor: float = 2.0
    lost_after_scans: int = 20
    odom_wrap_span: float = DISTANCE_WRAP_SPAN
    lost_position_std: float = 0.3
    lost_heading_std: float = math.radians(10.0)
    # --- failing safely (docs/localization.md, "Knowing when it is lost") ---
    inflate_max_rho_std: float = 0.05
    inflate_max_heading_std: float = math.radians(3.0)
    line_lost_after: int = 40
    cov_floor_xy: float = 0.0
    cov_floor_theta: float = 0.0
    scan_latency: float = 0.0
    nis_window: int = 40
    nis_quantile: float = 0.999
    check_every: int = 40
    check_half_xy: float = 1.5
    check_half_heading: float = math.radians(60.0)
    check_moved_xy: float = 0.15
    check_moved_heading: float = math.radians(5.0)
    check_inlier_distance: float = 0.08
    check_inlier_gain: float = 0.05
    check_min_inliers: float = 0.5
    confirm_scans: int = 5
    reloc_every: int = 4
    global_after: int = 3
    reloc_std: tuple[float, float, float] = (0.05, 0.05, math.radians(2.0))
    match: MatchParams = MatchParams()
    check_match: MatchParams = MatchParams(coarse_step=0.2, candidates=3)  # a cheaper search for the check

    @classmethod
    def for_sensors(cls, cfg: SensorConfig, **overrides) -> "LocalizerParams":
        """Parameters whose error budget matches the [sensors] table: the bounds of the errors every point
        of a line shares (laser bias, map offset and rotation; uniform within ±b has σ = b/√3) become the
        line-feature floors and the covariance floor, the laser's mean age against odometry is compensated."""
        base = ExtractionParams()
        sys_rho = (cfg.laser_bias**2 + cfg.map_offset**2 + cfg.laser_pattern**2 / 30.0) / 3.0
        sys_alpha = math.radians(cfg.map_rotation) ** 2 / 3.0
        extraction = replace(base, rho_var_floor=base.rho_var_floor + sys_rho,
                             alpha_var_floor=base.alpha_var_floor + sys_alpha)
        values = dict(extraction=extraction, cov_floor_xy=1.4 * math.sqrt(sys_rho),
                      cov_floor_theta=1.4 * math.sqrt(sys_alpha),
                      scan_latency=0.5 * (cfg.laser_latency[0] + cfg.laser_latency[1]) + 0.5 * cfg.laser_sweep)
        values.update(overrides)
        return cls(**values)  # type: ignore[arg-type]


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
    mode: str = "tracking"  # "confirming" (not yet trusted), "tracking", "lost" (relocalizing)
    lost_lines: frozenset = frozenset()  # lines gated line_lost_after scans in a row
    nis: tuple = ()  # normalised innovations squared of the last accepted lines
    scans_since_check: int = 0
    confirmed_scans: int = 0  # scans with a matched line since (re)initialisation
    reloc_attempts: int = 0
    scans_lost: int = 0
    last_motion: np.ndarray = field(default_factory=lambda: np.zeros(3))  # pose change of the last prediction
    last_match: float = -1.0  # score of the last check or relocalization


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
    """What a step did: odometry status, lines matched, per-line reports, tracking flag, covariance inflated,
    the mode after the step and what happened to it ("" or e.g. "lost:check", "relocalized", "confirmed")."""

    odom_status: str
    lines_matched: int
    lines: list[LineReport]
    tracking: bool
    inflated: bool = False
    mode: str = "tracking"
    event: str = ""


def initial_state(pose: np.ndarray, std: np.ndarray, mode: str = "tracking") -> LocalizerState:
    """Filter state at pose (3,) with diagonal standard deviations std (3,) [m, m, rad].

    mode "confirming": not trusted until the first consistency check (the service starts so);
    "lost": relocalize first (an initial pose known only roughly)."""
    pose = np.asarray(pose, dtype=float).reshape(-1)
    std = np.asarray(std, dtype=float).reshape(-1)
    if pose.shape != (3,) or std.shape != (3,) or not np.all(np.isfinite(pose)):
        raise LocalizationSettingsError(f"initial pose and std must be 3 finite values, got {pose} and {std}")
    if np.any(std <= 0.0):
        raise LocalizationSettingsError(f"initial standard deviations must be > 0, got {std}")
    return LocalizerState(pose.copy(), np.diag(std**2), mode=mode, tracking=mode == "tracking")


def _inflate_along(cov: np.ndarray, h: np.ndarray, max_std: float) -> tuple[np.ndarray, bool]:
    """Double the variance along the unit direction h (3,), at most to max_std²: only what the gated line
    measures grows, and never beyond the bound."""
    var = float(h @ cov @ h)
    add = min(var, max_std**2 - var)
    if add <= 0.0:
        return cov, False
    return cov + add * np.outer(h, h), True


def reported_cov(cov: np.ndarray, params: LocalizerParams) -> np.ndarray:
    """The covariance to publish: the filter's own (the random part, which sets its gains) with the position
    eigenvalues raised to cov_floor_xy² and the heading variance to cov_floor_theta² — the error of the map
    and the laser's calibration, which no number of scans averages away. Kept out of the filter: a floor
    inside would make every scan pull the estimate (a jittering pose the arm cannot settle on)."""
    return _floor_cov(cov, params.cov_floor_xy, params.cov_floor_theta)


def _floor_cov(cov: np.ndarray, floor_xy: float, floor_theta: float) -> np.ndarray:
    """Raise the position covariance's eigenvalues to floor_xy² and the heading variance to floor_theta²."""
    if floor_xy <= 0.0 and floor_theta <= 0.0:
        return cov
    out = cov.copy()
    w, V = np.linalg.eigh(out[:2, :2])
    low = w < floor_xy**2
    if np.any(low):
        out[:2, :2] += V @ np.diag(np.where(low, floor_xy**2 - w, 0.0)) @ V.T
    if out[2, 2] < floor_theta**2:
        out[2, 2] = floor_theta**2
    return out


def _nis_threshold(window: int, quantile: float) -> float:
    """Upper bound of the mean NIS of ``window`` 2-dof innovations (chi-square, Wilson–Hilferty)."""
    k = 2.0 * window
    z = {0.99: 2.326, 0.999: 3.090, 0.9999: 3.719}.get(round(quantile, 4), 3.090)
    return k * (1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))) ** 3 / window


def localize_step(
    state: LocalizerState,
    odom: OdomReading | None,
    scan: ScanReading | None,
    lines: list[MapLine],
    params: LocalizerParams,
    map_field: DistanceField | None = None,
) -> tuple[LocalizerState, StepReport]:
    """Predict with odom (if any), update with the lines found in scan (if any). Returns a new state.

    With a map distance ``map_field`` the track is also checked against the map (correlative matching) and,
    when lost, relocalized (docs/localization.md, "Knowing when it is lost").
    """
    mean, cov = state.mean.copy(), state.cov.copy()
    last = state.last_dist
    odom_status = "missing"
    motion = state.last_motion
    if odom is not None:
        dist = np.asarray(odom.dist, dtype=float)
        max_step = RMP_WHEEL_SPEED_MAX * odom.dt + 0.02
        inc = wheel_increment(last, dist, np.asarray(odom.speed, dtype=float) * odom.dt, max_step, params.odom_wrap_span)
        before = mean
        mean, cov = predict_pose(mean, cov, inc, params.noise, odom.dt)
        motion = mean - before
        motion[2] = float(wrap_angle(motion[2]))
        motion = motion * (params.scan_latency / odom.dt if odom.dt > 0 else 0.0)
        last, odom_status = dist.copy(), inc.status

    reports: list[LineReport] = []
    matched = 0
    scans_without = state.scans_without_match
    streak = dict(state.gated_streak)
    lost_lines = set(state.lost_lines)
    nis = list(state.nis)
    inflated = False
    mode = state.mode
    outcome: CheckOutcome | None = None
    counters = dict(state.counters)
    pts = None
    if scan is not None:
        pts = scan_points(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_max, np.array(LASER_MOUNT[:2]))
    if pts is not None and mode != "lost":
        # The scan is older than this tick's odometry: update the pose it was taken from, then move on.
        mean = mean - motion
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
                lost_lines.discard(i)
                nis.append(up.mahalanobis2)
            else:
                streak[i] = streak.get(i, 0) + 1
        for i in range(len(lines)):
            if extractions[i].fit is None:
                streak.pop(i, None)
        mean = mean + motion
        mean[2] = float(wrap_angle(mean[2]))
        newly_lost = False
        for i, n in streak.items():
            if n >= params.line_lost_after and map_field is not None:
                if i not in lost_lines:
                    lost_lines.add(i)
                    newly_lost = True
                    counters["lines_lost"] = counters.get("lines_lost", 0) + 1
            elif i not in lost_lines and n % params.inflate_after_gated == 0:
                # bounded inflation along what this line measures: its normal and the heading
                _, H = predict_line(mean, lines[i])
                cov, a = _inflate_along(cov, H[0] / max(np.linalg.norm(H[0]), 1e-12), params.inflate_max_rho_std)
                cov, b = _inflate_along(cov, np.array([0.0, 0.0, 1.0]), params.inflate_max_heading_std)
                inflated = inflated or a or b
        scans_without = 0 if matched else scans_without + 1
        nis = nis[-params.nis_window:]
        if map_field is not None:
            outcome = _check_track(state, mean, cov, pts.xy, map_field, params, matched, scans_without,
                                   newly_lost, nis, counters)
    elif pts is not None and map_field is not None:  # lost: relocalize every reloc_every scans
        outcome = _relocalize(state, mean, cov, pts.xy, map_field, params, counters)
    if outcome is None:
        outcome = CheckOutcome(mode, "", mean, cov)
    if outcome.event not in ("", "reloc_failed"):
        # a new start for the innovation window; a lost line stays lost until it is accepted again,
        # except after a relocalization, which starts everything afresh
        nis = []
    if outcome.event in ("relocalized", "lost:check", "lost:score", "lost:no_lines"):
        streak, lost_lines = {}, set()
    if outcome.event == "relocalized":
        scans_without = 0
    mode, mean, cov = outcome.mode, outcome.mean, outcome.cov

    if odom_status in ("wrap", "reset", "jump"):
        counters[f"odom_{odom_status}"] = counters.get(f"odom_{odom_status}", 0) + 1
    if inflated:
        counters["cov_inflated"] = counters.get("cov_inflated", 0) + 1
    if outcome.event and outcome.event not in ("checked", "reloc_failed"):
        key = "event_" + outcome.event.replace(":", "_")
        counters[key] = counters.get(key, 0) + 1
    confident = (
        math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]).max(), 0.0)) <= params.lost_position_std
        and math.sqrt(max(float(cov[2, 2]), 0.0)) <= params.lost_heading_std
    )
    tracking = scans_without < params.lost_after_scans and confident and mode == "tracking"
    scanned = scan is not None
    restarted = outcome.event == "relocalized"
    checked = bool(outcome.event) and outcome.event != "reloc_failed"
    new_state = LocalizerState(
        mean=mean, cov=cov, last_dist=last, scans_without_match=scans_without, tracking=tracking,
        counters=counters, gated_streak=streak, mode=mode, lost_lines=frozenset(lost_lines), nis=tuple(nis),
        scans_since_check=0 if checked else state.scans_since_check + int(scanned),
        confirmed_scans=0 if restarted else state.confirmed_scans + int(matched > 0),
        reloc_attempts=0 if mode != "lost" else state.reloc_attempts + int(outcome.event == "reloc_failed"),
        scans_lost=state.scans_lost + int(scanned) if mode == "lost" else 0,
        last_motion=motion, last_match=state.last_match if outcome.score is None else outcome.score,
    )
    return new_state, StepReport(odom_status, matched, reports, tracking, inflated, mode, outcome.event)


class CheckOutcome(NamedTuple):
    """What the check or a relocalization attempt decided: mode, event ("" when nothing ran), the pose and
    covariance to go on with, and the correlative score it measured (None when nothing ran)."""

    mode: str
    event: str
    mean: np.ndarray
    cov: np.ndarray
    score: float | None = None


def lines_jacobian(mean: np.ndarray, line: MapLine) -> tuple[np.ndarray, np.ndarray]:
    from .lines import predict_line

    return predict_line(mean, line)


def _check_track(state: LocalizerState, mean: np.ndarray, cov: np.ndarray, points: np.ndarray,
                 map_field: DistanceField, params: LocalizerParams, matched: int, scans_without: int,
                 newly_lost: bool, nis: list, counters: dict) -> CheckOutcome:
    """The consistency check of a tracking or confirming filter: due every check_every scans, at once when a
    line is lost or the innovations are inconsistent, and to confirm a (re)initialised track."""
    mode = state.mode
    if scans_without >= params.lost_after_scans:
        return CheckOutcome("lost", "lost:no_lines", mean, cov)
    confirmed = state.confirmed_scans + int(matched > 0)
    due = state.scans_since_check + 1 >= params.check_every
    inconsistent = (len(nis) >= params.nis_window
                    and float(np.mean(nis)) > _nis_threshold(params.nis_window, params.nis_quantile))
    if mode == "confirming":
        if confirmed < params.confirm_scans:
            return CheckOutcome(mode, "", mean, cov)
    elif not (due or newly_lost or inconsistent):
        return CheckOutcome(mode, "", mean, cov)
    if inconsistent:
        counters["nis_inconsistent"] = counters.get("nis_inconsistent", 0) + 1
    mp = params.check_match
    here = relocalize.score_pose(map_field, relocalize.subsample(points, mp.max_points), mean, mp.sigma_fine)
    best = relocalize.search(map_field, points, mean, params.check_half_xy, params.check_half_heading, mp)
    moved = (np.linalg.norm(best.pose[:2] - mean[:2]) > params.check_moved_xy
             or abs(wrap_angle(best.pose[2] - mean[2])) > params.check_moved_heading)
    n = points.shape[0]
    inliers_here = relocalize.inlier_count(map_field, points, mean, params.check_inlier_distance)
    if moved:
        gain = relocalize.inlier_count(map_field, points, best.pose, params.check_inlier_distance) - inliers_here
        if gain >= max(8, params.check_inlier_gain * n):
            return CheckOutcome("lost", "lost:check", mean, cov, here)
    if inliers_here < params.check_min_inliers * n:
        return CheckOutcome("lost", "lost:score", mean, cov, here)
    if mode == "confirming":
        return CheckOutcome("tracking", "confirmed", mean, cov, here)
    return CheckOutcome(mode, "checked", mean, cov, here)


def _relocalize(state: LocalizerState, mean: np.ndarray, cov: np.ndarray, points: np.ndarray,
                map_field: DistanceField, params: LocalizerParams, counters: dict) -> CheckOutcome:
    """One relocalization attempt (every reloc_every scans while lost): around the estimate first, the
    whole map after global_after failed attempts. An accepted match restarts the filter, confirming."""
    if state.scans_lost % params.reloc_every != 0:
        return CheckOutcome("lost", "", mean, cov)
    mp = params.match
    center = None if state.reloc_attempts >= params.global_after else mean
    match = relocalize.search(map_field, points, center, params.check_half_xy, params.check_half_heading, mp)
    counters["reloc_attempts"] = counters.get("reloc_attempts", 0) + 1
    if not relocalize.accepted(match, mp):
        return CheckOutcome("lost", "reloc_failed", mean, cov, match.score)
    return CheckOutcome("confirming", "relocalized", match.pose.copy(), np.diag(np.array(params.reloc_std) ** 2),
                        match.score)
