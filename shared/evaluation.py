"""The run's evaluation: joins the streams of a run tick by tick and writes its outputs (docs/outputs.md).

It listens (never commands): truth/state, truth/events, coord/weights,
coord/plan, state/pose and the controllers' telemetry. Rows are assembled per
simulator tick, so a lockstep run gives the same ``timeline.csv`` whatever the
arrival order. ``finish`` writes metrics.json, timeline.csv, weights.png and
trajectory.png.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared import keys
from shared.geometry import wrap_angle
from shared.kinematics import VELOCITY_LIMITS
from shared.scenario import PLACE_TOLERANCE, Scenario

TIMELINE_COLUMNS = [
    "t", "w_mobile", "w_acquisition", "w_retract",
    "platform_w_tar", "platform_w_obs", "arm_w_tar", "arm_w_obs",
    "true_x", "true_y", "true_theta", "est_x", "est_y", "est_theta", "phase",
]
# Which message field fills which timeline column.
SOURCES = {
    keys.WEIGHTS: {"w_mobile": "w_mobile", "w_acquisition": "w_acquisition", "w_retract": "w_retract"},
    keys.POSE: {"est_x": "x", "est_y": "y", "est_theta": "theta"},
    keys.PLAN: {"phase": "phase"},
    keys.TRUTH_STATE: {"true_x": "x", "true_y": "y", "true_theta": "theta"},
    keys.telemetry("platform_control", "state"): {"platform_w_tar": "w_tar", "platform_w_obs": "w_obs"},
    keys.telemetry("arm_control", "tool"): {"arm_w_tar": "w_tar", "arm_w_obs": "w_obs"},
}


# NEES of a consistent 3-dof estimate lies in this band 95 % of the time (chi-square, 3 dof).
NEES_BAND_3DOF = (0.2158, 9.3484)


@dataclass
class RunRecorder:
    scenario: Scenario
    seed: int | None = None  # the seed the simulator actually ran (None: the scenario's)
    rows: dict[int, dict] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    last_truth: dict | None = None
    last_plan: dict | None = None
    max_tick: int = -1
    max_qd_ratio: float = 0.0
    max_cmd_qd_ratio: float = 0.0  # commanded joint speeds (cmd/arm) over the limits, before the sim clips them
    sim_health: dict = field(default_factory=dict)
    started_wall: float = field(default_factory=time.monotonic)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    # the route layer's routes (plan/route), each distinct one once, in order; its last message
    routes: list[np.ndarray] = field(default_factory=list)
    last_route: dict | None = None
    # every applied run-time parameter change (srv/<service>/params/events)
    param_changes: list[dict] = field(default_factory=list)

    # every service's health: the sim's figures, and each one's authority verdicts (unauthorised drops)
    health: dict[str, dict] = field(default_factory=dict)
    own_authority: Any = None  # the recorder's own Bus authority (shared/authority.py), set by whoever subscribes

    KEYS = tuple(SOURCES) + (keys.TRUTH_EVENTS, keys.ROUTE, keys.CMD_ARM, "health/*", keys.SRV_PARAM_EVENTS_ALL)

    def on_message(self, key: str, msg: dict) -> None:
        """Bus callback: store only (it runs on a zenoh thread)."""
        with self._lock:
            if key == keys.TRUTH_EVENTS:
                if msg.get("kind") == "collision" and self.last_plan is not None:
                    msg = msg | {"during_task": self.last_plan.get("task")}  # the coordinator's task at the time
                self.events.append(msg)
                return
            if key == keys.ROUTE:
                self._on_route(msg)
                return
            if key.startswith("health/"):
                self.health[key.split("/", 1)[1]] = msg
                if key == keys.health("sim"):
                    self.sim_health = msg
                return
            if key.startswith("srv/"):
                self.param_changes.append({k: msg.get(k) for k in ("service", "who", "tick", "requested_tick", "changes",
                                                                   "refused") if k in msg})
                return
            if key == keys.CMD_ARM:
                qd = np.asarray(msg.get("qd", np.zeros(7)), dtype=float)
                if np.all(np.isfinite(qd)):
                    self.max_cmd_qd_ratio = max(self.max_cmd_qd_ratio, float(np.max(np.abs(qd) / VELOCITY_LIMITS)))
                return
            tick = msg.get("tick")
            if tick is None:
                return
            row = self.rows.setdefault(tick, {})
            for column, name in SOURCES.get(key, {}).items():
                value = msg.get(name)
                if value is not None:
                    row[column] = value if isinstance(value, str) else float(value)
            if key == keys.TRUTH_STATE:
                row["t"] = float(msg.get("t", msg["stamp"]))
                self.last_truth = msg
                self.max_tick = max(self.max_tick, tick)
                qd = np.asarray(msg.get("qd", np.zeros(7)), dtype=float)
                self.max_qd_ratio = max(self.max_qd_ratio, float(np.max(np.abs(qd) / VELOCITY_LIMITS)))
                row["_platform_clearance"] = float(msg.get("platform_clearance", math.inf))
                row["_arm_clearance"] = float(msg.get("arm_clearance", math.inf))
            elif key == keys.PLAN:
                self.last_plan = msg
            elif key == keys.POSE:
                row["_tracking"] = bool(msg.get("tracking", True))
                row["_cov"] = np.asarray(msg.get("cov"), dtype=float).reshape(3, 3)

    def _on_route(self, msg: dict) -> None:
        self.last_route = msg
        wp = np.asarray(msg.get("waypoints", []), dtype=float).reshape(-1, 2)
        if len(wp) >= 2 and (not self.routes or self.routes[-1].shape != wp.shape
                             or not np.allclose(self.routes[-1], wp)):
            self.routes.append(wp)

    # -- results -------------------------------------------------------------
    def timeline(self) -> list[dict]:
        with self._lock:
            ticks = sorted(self.rows)
            out = []
            for k in ticks:
                row = self.rows[k]
                if "t" not in row:
                    continue
                out.append({c: row.get(c, "" if c == "phase" else math.nan) for c in TIMELINE_COLUMNS}
                           | {k2: v for k2, v in row.items() if k2.startswith("_")})
                if row.get("phase") == "done":
                    break  # the mission ends here; ticks until the simulator stops are not part of it
            return out

    def task_results(self) -> list[dict]:
        truth = self.last_truth or {}
        objects = truth.get("objects", {})
        results = []
        with self._lock:
            events = list(self.events)
        # The coordinator's own account of each task (coord/plan.tasks): its failure code and attempts.
        plan_tasks = (self.last_plan or {}).get("tasks") or []
        ended_by_time = truth.get("t", 0.0) >= self.scenario.max_time
        for i, task in enumerate(self.scenario.tasks):
            told = plan_tasks[i] if i < len(plan_tasks) and isinstance(plan_tasks[i], dict) else {}
            grasps = [e for e in events if e.get("kind") == "grasp" and e.get("object") == task.pick]
            releases = [e for e in events if e.get("kind") == "release" and e.get("object") == task.pick]
            final = objects.get(task.pick)
            error = float(np.linalg.norm(np.asarray(final) - task.place)) if final is not None else math.inf
            placed = bool(releases) and truth.get("holding") != task.pick and error <= PLACE_TOLERANCE
            collided = any(e.get("kind") == "collision" and e.get("during_task") == i for e in events)
            failure = None
            if not placed:
                # the coordinator's code; else the run ran out of time or the object landed off its place
                failure = told.get("failure") or ("collision" if collided else "timeout" if ended_by_time else "place_missed")
            elif collided:
                failure = "collision"
            t_arrived = told.get("t_arrived_s")
            results.append({
                "pick": task.pick,
                "picked": bool(grasps),
                "placed": placed,
                "place_error_m": round(error, 4) if math.isfinite(error) else None,
                "t_picked_s": grasps[0].get("t") if grasps else None,
                "t_placed_s": releases[-1].get("t") if releases else None,
                "failure": failure,
                "attempts": int(told.get("attempts", 0)),
                "place_attempts": int(told.get("place_attempts", 0)),
                "t_arrived_s": t_arrived,
                "arrival_to_grasp_s": round(grasps[0]["t"] - t_arrived, 3) if grasps and t_arrived is not None else None,
                # the localization's share of the place error: the pose estimate's error when it was let go
                "pose_error_at_release_m": self._pose_error_at(releases[-1].get("t")) if releases else None,
            })
        return results

    def object_results(self) -> dict[str, dict]:
        """Each object: where it stood (the scenario), where it ended (truth), how far apart, and how far
        the robot pushed it across its surface (the simulator's push model, docs/simulator.md). An object
        no task picks must end where it stood: its ``displacement_m`` is how far it was disturbed."""
        truth = self.last_truth or {}
        final, pushed = truth.get("objects", {}), truth.get("objects_pushed", {})
        picked = {t.pick for t in self.scenario.tasks}
        out = {}
        for o in self.scenario.objects:
            end = final.get(o.name)
            out[o.name] = {
                "start": [round(float(v), 4) for v in o.position],
                "end": [round(float(v), 4) for v in end] if end is not None else None,
                "displacement_m": round(float(np.linalg.norm(np.asarray(end) - o.position)), 4) if end is not None else None,
                "pushed_m": round(float(pushed.get(o.name, 0.0)), 4),
                "picked": o.name in picked,
            }
        return out

    def _pose_error_at(self, t: float | None) -> float | None:
        """Horizontal error (m) of the pose estimate at the timeline row nearest ``t`` (s)."""
        if t is None:
            return None
        rows = [r for r in self.timeline() if all(isinstance(r[c], float) and math.isfinite(r[c])
                                                  for c in ("true_x", "true_y", "est_x", "est_y"))]
        if not rows:
            return None
        r = min(rows, key=lambda r: abs(r["t"] - t))
        return round(math.hypot(r["true_x"] - r["est_x"], r["true_y"] - r["est_y"]), 4)

    def metrics(self, wall_time_s: float, ended_by: str) -> dict:
        rows = self.timeline()
        truth = self.last_truth or {}
        tasks = self.task_results()
        errors, heading, nees = [], [], []
        not_tracking = 0
        dt = 1.0 / self.scenario.rate
        for r in rows:
            if all(isinstance(r[c], float) and math.isfinite(r[c]) for c in ("true_x", "true_y", "est_x", "est_y")):
                errors.append(math.hypot(r["true_x"] - r["est_x"], r["true_y"] - r["est_y"]))
                heading.append(math.degrees(abs(float(wrap_angle(r["true_theta"] - r["est_theta"])))))
                cov = r.get("_cov")
                if cov is not None and np.all(np.isfinite(cov)):
                    e = np.array([r["true_x"] - r["est_x"], r["true_y"] - r["est_y"],
                                  float(wrap_angle(r["true_theta"] - r["est_theta"]))])
                    try:
                        nees.append(float(e @ np.linalg.solve(cov, e)))
                    except np.linalg.LinAlgError:
                        pass  # a singular covariance gives no NEES for that tick; the mean is over the others
            if r.get("_tracking") is False:
                not_tracking += 1
        collisions = [e for e in self.events if e.get("kind") == "collision"]
        counters = truth.get("counters", {})
        sim_time = rows[-1]["t"] if rows else 0.0
        success = (
            bool(tasks)
            and all(t["placed"] for t in tasks)
            and not collisions
            and sim_time <= self.scenario.max_time
            and ended_by == "done"
        )
        return {
            "scenario": self.scenario.name,
            "seed": self.scenario.seed if self.seed is None else self.seed,
            "scenario_seed": self.scenario.seed,
            "sensor_profile": self.scenario.sensors.profile,
            "success": success,
            "ended_by": ended_by,
            "tasks": tasks,
            "sim_time_s": round(sim_time, 3),
            "wall_time_s": round(wall_time_s, 3),
            "ticks": len(rows),
            "collisions": len(collisions),
            "collision_events": collisions[:20],
            "min_platform_clearance_m": _finite_or_none(truth.get("min_platform_clearance")),
            "min_arm_clearance_m": _finite_or_none(truth.get("min_arm_clearance")),
            "min_clearance_m": {part: _finite_or_none(c if c < 1e5 else None) for part, c in (truth.get("min_part_clearance") or {}).items()},
            "objects": self.object_results(),
            "localization": {
                "rms_position_error_m": _rms(errors),
                "max_position_error_m": round(max(errors), 4) if errors else None,
                "rms_heading_error_deg": _rms(heading),
                "mean_nees": round(float(np.mean(nees)), 3) if nees else None,
                "nees_in_95_band": round(float(np.mean([(NEES_BAND_3DOF[0] <= v <= NEES_BAND_3DOF[1]) for v in nees])), 4)
                if nees else None,
                "time_not_tracking_s": round(not_tracking * dt, 3),
            },
            "lockstep": {
                "command_timeouts": dict(self.sim_health.get("command_timeouts", {})),
            },
            "final_state": {
                "v_mps": _finite_or_none(truth.get("v")),
                "omega_radps": _finite_or_none(truth.get("omega")),
                "max_abs_qd_radps": round(float(np.max(np.abs(truth.get("qd", np.zeros(7))))), 4) if truth else None,
            },
            "route": self._route_metrics(),
            "param_changes": sorted(self.param_changes, key=lambda e: (e.get("tick") or 0, e.get("service") or "")),
            "authority": self._authority_metrics(),
            # the simulator's independent safety layer (sim/safety.py): ticks it overrode the commander
            "safety": {"platform_slowdowns": int(counters.get("safety_platform_slowdowns", 0)),
                       "arm_holds": int(counters.get("safety_arm_holds", 0))},
            "limits": {
                "max_joint_velocity_ratio": round(self.max_qd_ratio, 4),
                "max_commanded_joint_velocity_ratio": round(self.max_cmd_qd_ratio, 4),
                "arm_accel_clips": int(counters.get("arm_accel_clips", 0)),
                "joint_limit_violations": int(counters.get("arm_position_clips", 0) + counters.get("arm_velocity_clips", 0)),
                "sim_counters": counters,
            },
        }

    def _authority_metrics(self) -> dict:
        """Messages dropped because their session does not hold the key's rightful service, per
        consumer (its last health report; ``run``: the recorder itself), and second sessions that
        declared a service (docs/architecture.md, "Who may publish what")."""
        with self._lock:
            reports = {name: h.get("authority") or {} for name, h in self.health.items()}
        if self.own_authority is not None:
            reports["run"] = self.own_authority.snapshot()
        unauthorised = {name: dict(r.get("unauthorised", {})) for name, r in reports.items() if r.get("unauthorised")}
        conflicts: dict[str, int] = {}
        for r in reports.values():
            for service, n in (r.get("conflicts") or {}).items():
                conflicts[service] = max(conflicts.get(service, 0), int(n))
        return {"unauthorised_total": int(sum(sum(v.values()) for v in unauthorised.values())),
                "unauthorised": unauthorised, "second_sessions": conflicts}

    def _route_metrics(self) -> dict | None:
        """The route layer's figures (None with ``--route off``: no plan/route was heard)."""
        last = self.last_route
        if last is None:
            return None
        return {"routes_planned": len(self.routes), "replans": int(last.get("replans", 0)),
                "recoveries": int(last.get("recoveries", 0)), "final_status": str(last.get("status", "")),
                "unreachable_reason": str(last.get("reason", ""))}

    def write(self, out: Path, wall_time_s: float, ended_by: str) -> dict:
        from shared import figures

        out.mkdir(parents=True, exist_ok=True)
        metrics = self.metrics(wall_time_s, ended_by)
        rows = self.timeline()
        with open(out / "timeline.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=TIMELINE_COLUMNS, extrasaction="ignore")
            writer.writeheader()
            for r in rows:
                writer.writerow({c: (f"{r[c]:.6g}" if isinstance(r[c], float) else r[c]) for c in TIMELINE_COLUMNS})
        clean = [{c: r[c] for c in TIMELINE_COLUMNS} for r in rows]
        if clean:
            figures.plot_weights(clean, out / "weights.png")
            picks = [self.scenario.object(t.pick).position[:2] for t in self.scenario.tasks]
            places = [t.place[:2] for t in self.scenario.tasks]
            figures.plot_trajectory(self.scenario, clean, picks, places, out / "trajectory.png", routes=self.routes)
        # metrics.json last, and atomically: whoever sees it can rely on every other output
        tmp = out / ".metrics.json.tmp"
        tmp.write_text(json.dumps(metrics, indent=2) + "\n")
        tmp.replace(out / "metrics.json")
        return metrics


def run_end(recorder: RunRecorder) -> str | None:
    """How the run has ended, as far as the recorder has heard: "done", "max_time" or None (still going)."""
    plan, truth = recorder.last_plan or {}, recorder.last_truth or {}
    if plan.get("phase") == "done":
        return "done"
    if truth.get("t", 0.0) >= recorder.scenario.max_time:
        return "max_time"
    return None


def _rms(values: list[float]) -> float | None:
    return round(float(np.sqrt(np.mean(np.square(values)))), 4) if values else None


def _finite_or_none(v):
    return round(float(v), 4) if v is not None and math.isfinite(float(v)) else None
