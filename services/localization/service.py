"""The localization service: the shell around ``localize_step`` (paper §III-E).

Inputs: sensor/odom, sensor/scan (lockstep: both of tick k). Outputs every step:
state/pose (x, y, theta, cov 3×3, lines_matched, tracking), telemetry/localization/lines
(per map line: gate counts, gate size, innovation, Mahalanobis distance, outcome) and
telemetry/localization/filter (standard deviations, odometry status, scans without a match) and
telemetry/localization/odometry (the dead-reckoning pose from the same odometry, for comparison).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from shared import keys, processes
from shared.runtime import Input, Service, StepContext

from . import params as run_params
from .exceptions import LocalizationError, LocalizationSettingsError, ScanError
from .lines import map_lines_from_segments
from .relocalize import distance_field
from .step import (
    LocalizerParams,
    LocalizerState,
    OdomReading,
    ScanReading,
    StepReport,
    initial_state,
    localize_step,
    reported_cov,
)

log = logging.getLogger("mobman.localization")

DEFAULT_INITIAL_STD = "0.2,0.2,5"  # m, m, deg: the start pose is known to about a hand's width
# An initial pose known worse than this is searched for over the whole map before the filter starts.
UNKNOWN_START_STD = (0.5, math.radians(30.0))  # m, rad


def parse_on_off(text: str) -> bool:
    """"on"/"off" (also true/false, 1/0, yes/no) for options that may come from the environment."""
    value = str(text).strip().lower()
    if value in ("on", "true", "1", "yes"):
        return True
    if value in ("off", "false", "0", "no"):
        return False
    raise LocalizationSettingsError(f"{text!r}: expected on or off")


def parse_triple(text: str, what: str) -> np.ndarray:
    """Three comma-separated finite numbers, e.g. "1.0,3.0,0.0". Raises LocalizationSettingsError."""
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError as exc:
        raise LocalizationSettingsError(f"{what} {text!r}: expected three comma-separated numbers") from exc
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise LocalizationSettingsError(f"{what} {text!r}: expected three comma-separated finite numbers")
    return values


class Localization(Service):
    """EKF pose tracking on odometry and the map's dominating lines (paper §III-E)."""

    name = processes.LOCALIZATION
    needs_scenario = True  # its walls are the map
    inputs = {keys.ODOM: Input(), keys.SCAN: Input()}

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--initial-pose", default=None, help="x,y,theta (m, m, rad); default: the scenario's robot.start")
        parser.add_argument("--initial-std", default=DEFAULT_INITIAL_STD,
                            help=f"standard deviations of the initial pose: x,y,theta (m, m, deg; default {DEFAULT_INITIAL_STD})")
        parser.add_argument("--laser-updates", type=parse_on_off, default=True,
                            help="on (default) or off: off publishes odometry alone on state/pose (for comparisons)")
        parser.add_argument("--lost-after-scans", type=int, default=LocalizerParams.lost_after_scans,
                            help="scans in a row without a matched line before tracking is declared lost")

    def __init__(self, settings):
        super().__init__(settings)
        args = settings.args
        scenario = settings.scenario
        self.lines = map_lines_from_segments(np.array([[w.start, w.end] for w in scenario.walls]).reshape(-1, 2, 2))
        pose = parse_triple(args.initial_pose, "--initial-pose") if args.initial_pose else scenario.robot.start
        std = parse_triple(args.initial_std, "--initial-std")
        std[2] = math.radians(std[2])
        if args.lost_after_scans < 1:
            raise LocalizationSettingsError(f"--lost-after-scans {args.lost_after_scans}: expected >= 1")
        # The filter's error budget comes from the [sensors] table: on a real robot it describes the
        # laser and the map as calibrated (bounds, not the values the simulator drew).
        self.params = LocalizerParams.for_sensors(scenario.sensors, lost_after_scans=args.lost_after_scans)
        # The correlative matcher sees everything the robot's map has: walls, box edges, pillars.
        self.field = distance_field(scenario.segments(), scenario.circles(), self.params.match)
        start_mode = "lost" if (max(std[0], std[1]) > UNKNOWN_START_STD[0] or std[2] > UNKNOWN_START_STD[1]) else "confirming"
        self.initial = (pose, std, start_mode)
        self.state: LocalizerState = initial_state(pose, std, start_mode)
        self.laser_updates = bool(args.laser_updates)
        # Dead reckoning beside the filter, on telemetry: what odometry alone would say.
        self.odometry_only: LocalizerState = initial_state(pose, std)
        self.ticks_not_tracking = 0
        self.events: dict[str, int] = {}
        self.last_tick: int | None = None
        self.last_scan_seq: int | None = None
        self.last_odom_stamp: float | None = None
        self.last_report: StepReport | None = None
        self.dropped: dict[str, int] = {}
        log.info("map: %d lines from %s; initial pose %s std %s", len(self.lines), settings.scenario_path, pose, std)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _odom(self, ctx: StepContext) -> OdomReading | None:
        msg = ctx.inputs[keys.ODOM]
        if msg is None or not ctx.fresh(keys.ODOM):
            return None
        stamp = float(msg["stamp"])
        dt = stamp - self.last_odom_stamp if self.last_odom_stamp is not None else ctx.dt
        self.last_odom_stamp = stamp
        if not 0.0 < dt < 1.0:  # a restart or a gap: the speed fallback uses the control period
            dt = ctx.dt
        return OdomReading(np.array([msg["dist_left"], msg["dist_right"]]), np.array([msg["v_left"], msg["v_right"]]), dt)

    def _scan(self, ctx: StepContext) -> ScanReading | None:
        msg = ctx.inputs[keys.SCAN]
        if msg is None or not ctx.fresh(keys.SCAN):
            return None
        if msg.get("seq") == self.last_scan_seq:  # realtime: the same scan twice would count its information twice
            return None
        self.last_scan_seq = msg.get("seq")
        return ScanReading(np.asarray(msg["ranges"], dtype=float), float(msg["angle_min"]),
                           float(msg["angle_increment"]), float(msg["range_max"]))

    def step(self, ctx: StepContext) -> dict[str, dict]:
        if ctx.tick is not None and self.last_tick is not None and ctx.tick < self.last_tick:
            # The simulator restarted: the platform is back at its start, and so is the filter.
            log.info("clock went back from tick %d to %d: filter re-initialised", self.last_tick, ctx.tick)
            self._drop("clock_restart")
            self.state = initial_state(*self.initial)
            self.odometry_only = initial_state(*self.initial[:2])
            self.last_scan_seq = self.last_odom_stamp = None
        self.last_tick = ctx.tick
        odom, scan = self._odom(ctx), self._scan(ctx)
        if not self.laser_updates:
            scan = None
        if odom is None:
            self._drop("odom_missing")
        try:
            self.state, report = localize_step(self.state, odom, scan, self.lines, self.params, self.field)
        except ScanError as exc:
            self._drop("bad_scan")
            log.warning("scan dropped: %s", exc)
            self.state, report = localize_step(self.state, odom, None, self.lines, self.params, self.field)
        except (LocalizationError, np.linalg.LinAlgError) as exc:
            # keep the previous estimate rather than publish a broken one
            self._drop("step_error")
            log.warning("localization step failed, estimate held: %s", exc)
            report = StepReport("held", 0, [], False)
        try:
            self.odometry_only, _ = localize_step(self.odometry_only, odom, None, self.lines, self.params)
        except (LocalizationError, np.linalg.LinAlgError):
            self._drop("odometry_only_error")
        self.last_report = report
        if not report.tracking:
            self.ticks_not_tracking += 1
        if report.event and report.event not in ("checked", "reloc_failed"):
            self.events[report.event] = self.events.get(report.event, 0) + 1
            st = self.state
            log.info("tick %s: %s -> %s at (%.3f, %.3f, %.1f deg), match score %.2f", ctx.tick, report.event,
                     report.mode, st.mean[0], st.mean[1], math.degrees(st.mean[2]), st.last_match)
        return self.outputs(report)

    def outputs(self, report: StepReport) -> dict[str, dict]:
        st = self.state
        cov = reported_cov(st.cov, self.params)
        pose = {"x": float(st.mean[0]), "y": float(st.mean[1]), "theta": float(st.mean[2]), "cov": cov,
                "lines_matched": int(report.lines_matched), "tracking": bool(report.tracking)}
        lines = [
            {
                "index": lr.index,
                "result": lr.reason,
                "wide_count": lr.wide_count,
                "narrow_count": lr.narrow_count,
                "wide_gate_m": float(lr.wide_gate),
                "innovation": [] if lr.innovation is None else [float(v) for v in lr.innovation],
                "mahalanobis2": -1.0 if lr.mahalanobis2 is None else float(lr.mahalanobis2),
            }
            for lr in report.lines
        ]
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        filt = {
            "std_x": float(std[0]), "std_y": float(std[1]), "std_theta": float(std[2]),
            "odom_status": report.odom_status, "scans_without_match": int(st.scans_without_match),
            "inflated": bool(report.inflated), "narrow_gate_m": float(self.params.extraction.narrow_width),
            "mode": report.mode, "event": report.event, "match_score": float(st.last_match),
            "nis_mean": float(np.mean(st.nis)) if st.nis else -1.0, "lost_lines": sorted(int(i) for i in st.lost_lines),
        }
        dr = self.odometry_only.mean
        odometry = {"x": float(dr[0]), "y": float(dr[1]), "theta": float(dr[2])}
        return {keys.POSE: pose, keys.telemetry("localization", "lines"): {"lines": lines},
                keys.telemetry("localization", "filter"): filt, keys.telemetry("localization", "odometry"): odometry}

    def param_declarations(self):
        return run_params.PARAMS

    def state_message(self) -> dict:
        """The filter's pose and covariance, its mode and whether it tracks."""
        st = self.state
        return {"x": float(st.mean[0]), "y": float(st.mean[1]), "theta": float(st.mean[2]),
                "cov": np.asarray(reported_cov(st.cov, self.params)).reshape(-1).tolist(), "mode": st.mode,
                "tracking": bool(st.tracking), "scans_without_match": int(st.scans_without_match)}

    def health_extra(self) -> dict:
        rep = self.last_report
        return {
            "tracking": bool(self.state.tracking),
            "lines_matched": 0 if rep is None else int(rep.lines_matched),
            "scans_without_match": int(self.state.scans_without_match),
            "filter_counters": dict(self.state.counters),
            "mode": self.state.mode,
            "ticks_not_tracking": int(self.ticks_not_tracking),
            "track_events": dict(self.events),
            "input_drops": dict(self.dropped),
        }
