"""The coordinator service: the upper level of the paper (Eq. 3-7), task sequencing, safety.

Inputs: state/pose, sensor/joints, sensor/gripper, perception/marker.
Outputs: coord/weights, coord/plan, cmd/gripper, telemetry/coordinator/*.

Safety supervisor: every watched service must hold its liveliness token and
every input must be fresh; otherwise the plan carries ``stop = true`` (the
controllers ramp to zero), the weights and the mission are frozen, and motion
resumes only when everything is back.
"""

from __future__ import annotations

import logging

import numpy as np

from services.coordinator import params as run_params
from services.coordinator.mission import Mission, Observation
from shared import authority, keys, processes, robot
from shared.dynamics import arrival
from shared.dynamics.competitive import integrate_competition
from shared.dynamics.params import TopLevelParams
from shared.dynamics.toplevel import ACQUISITION, MOBILE, RETRACT, hold_mobile_until_retract, toplevel_competition
from shared.kinematics import tool_pose
from shared.runtime import Input, Service, StepContext

log = logging.getLogger("mobman.coordinator")

# No target (mission done): the arm retracts and the platform has nothing to reach.

UNTRACKED = "pose not trusted"  # stop reason while state/pose.tracking is false
NO_TARGET_ALPHA = np.array([-1.0, -1.0, 1.0])
PHASE_CHANGES_KEPT = 500


def tool_in_world(pose_xyt, q) -> np.ndarray:
    """Tool pose (4x4, world) from the estimated platform pose and the joint angles."""
    return robot.arm_base_in_world(float(pose_xyt[0]), float(pose_xyt[1]), float(pose_xyt[2])) @ tool_pose(q)


def marker_aligned(marker: dict | None) -> bool:
    """The visual servo is done when perception says the visible marker is aligned (docs/perception.md)."""
    return bool(marker is not None and marker.get("visible") and marker.get("aligned", False))


def _unreachable_target(route: dict | None) -> np.ndarray | None:
    """The target plan/route reports unreachable, or None."""
    if route is None or route.get("status") != "unreachable" or route.get("target") is None:
        return None
    return np.asarray(route["target"], dtype=float)


def _route_left(route: dict | None, pose: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(target, length of route left from the pose) of plan/route while it follows a route, or None."""
    if route is None or route.get("target") is None or route.get("status") in ("idle", "unreachable"):
        return None
    wp = np.asarray(route.get("waypoints", ()), dtype=float).reshape(-1, 2)
    nxt = int(route.get("next", -1))
    if len(wp) == 0 or not 0 <= nxt < len(wp):
        return None
    left = float(np.linalg.norm(wp[nxt] - pose[:2]) + np.linalg.norm(np.diff(wp[nxt:], axis=0), axis=1).sum())
    return np.asarray(route["target"], dtype=float), left


PICK_PHASES = ("approach", "servo", "reach", "close", "lift")  # the platform target is the pick's stand point
# the arm works at the stand point: once the platform has arrived, Mobile stays off
WORKING_PHASES = ("servo", "reach", "close", "lift", "lower", "release", "withdraw")
OUTPUT_MAX_AGE_S = 0.3  # s (realtime): a commander whose output is older is taken for frozen


class Coordinator(Service):
    """Upper-level competitive dynamics (Eq. 3-7), task sequencing and the safety supervisor."""

    name = processes.COORDINATOR
    needs_scenario = True
    inputs = {
        keys.POSE: Input(),
        keys.JOINTS: Input(),
        keys.GRIPPER: Input(),
        keys.MARKER: Input(),
        # the route layer's verdict; a tick late (it follows coord/plan), not required: absent
        # with platform control's --route off
        keys.ROUTE: Input(lag=1, required=False),
        # the commanders' outputs, for their age: a frozen controller keeps its liveliness token
        # for the whole lease (2 s), its outputs stop at once (lockstep: 3 ticks; realtime: 0.3 s)
        keys.CMD_WHEELS: Input(lag=1, required=False, max_age=OUTPUT_MAX_AGE_S),
        keys.CMD_ARM: Input(lag=1, required=False, max_age=OUTPUT_MAX_AGE_S),
    }
    OPTIONAL = (keys.ROUTE,)  # never a reason to stop
    OUTPUTS = (keys.CMD_WHEELS, keys.CMD_ARM)  # a reason to stop once they have come (not before the first)

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--watch", default=",".join(processes.SUPERVISED),
                            help="services whose liveliness the supervisor requires")

    def __init__(self, settings):
        super().__init__(settings)
        self.scenario = settings.scenario
        self.params = TopLevelParams()
        self.q_home = np.asarray(self.scenario.robot.arm_home, dtype=float)
        self.mission = Mission(self.scenario)
        self.watched = tuple(s for s in settings.args.watch.split(",") if s)
        self.w = np.array([0.1, 0.1, 0.1])  # Mobile, Acquisition, Retract: small, the dynamics decide
        self.stopped_ticks = 0
        self.stop_reason = "starting"
        self.untracked_waits = 0  # times the mission waited for localization to trust its pose again
        self.untracked_ticks = 0
        self.last_plan = None
        self.last_weights: dict = {}
        # every phase change (the last PHASE_CHANGES_KEPT): srv/coordinator/state carries them, so a watcher
        # misses none; a tuple replaced whole, as the Zenoh thread reads it while the loop appends
        self.phase_changes: tuple[dict, ...] = ()
        self.arrival = arrival.Arrival()  # has the platform arrived at its target (Eq. 4-6 with the heading)
        self.phase_seq = 0
        self.outputs_seen: set[str] = set()  # command keys heard at least once (silence is then a fault)

    # -- supervisor ------------------------------------------------------------
    def _stop_reason(self, ctx: StepContext) -> str | None:
        missing = [s for s in self.watched if s not in ctx.alive]
        if missing:
            return "not alive: " + ",".join(missing)
        second = sorted(s for s in ctx.conflicts if s in authority.COMMANDERS)
        if second:  # two sessions claim one commander: which one drives is not known, so nothing does
            return "second commander: " + ",".join(second)
        self.outputs_seen.update(k for k in self.OUTPUTS if ctx.fresh(k))
        frozen = [k for k in self.OUTPUTS if k in self.outputs_seen and not ctx.fresh(k)]
        if frozen:
            return "commander silent: " + ",".join(frozen)
        stale = [k for k in ctx.stale() if k not in self.OPTIONAL and k not in self.OUTPUTS]
        if stale:
            return "stale: " + ",".join(stale)
        pose = ctx.inputs[keys.POSE]
        if pose is not None and pose.get("tracking") is False:
            # localization does not trust its pose: no phase advances (no grasp starts), everything
            # holds still, and the mission resumes where it was once tracking is back
            return UNTRACKED
        return None

    def _weights_message(self, alpha, gamma, d_tar) -> dict:
        return {
            "w_mobile": float(self.w[MOBILE]),
            "w_acquisition": float(self.w[ACQUISITION]),
            "w_retract": float(self.w[RETRACT]),
            "alpha_mobile": float(alpha[MOBILE]),
            "alpha_acquisition": float(alpha[ACQUISITION]),
            "alpha_retract": float(alpha[RETRACT]),
            "gamma_retract_mobile": float(gamma[RETRACT, MOBILE]),
            "d_tar": float(d_tar),
        }

    def _facing(self, plan) -> float | None:
        """At the pick's stand point (approach to lift): the heading that faces the object from it,
        else None (the place is approached as in the paper: a turn there would swing the held object).
        Kept after the approach so that platform control's heading attractor points the same way while
        Mobile's weight decays: without it a base 2 cm from its stand point turned toward that point,
        90 degrees, under the servo (household-s2-0002)."""
        if plan.phase not in PICK_PHASES or plan.platform_target is None or plan.task is None:
            return None
        obj = self.scenario.object(self.scenario.tasks[plan.task].pick)
        return arrival.facing_heading(plan.platform_target, obj.position[:2])

    def _plan_message(self, plan, stop: bool, reason: str | None, heading: float | None = None) -> dict:
        return {
            "platform_heading": None if stop else heading,
            "phase": plan.phase,
            "task": plan.task,
            "task_name": None if plan.task is None else self.scenario.tasks[plan.task].pick,
            "platform_target": plan.platform_target,
            "tool_target": plan.tool_target,
            "visual_servo": bool(plan.visual_servo and not stop),
            "stop": stop,
            "stop_reason": reason or "",
            "tasks": [
                {"pick": r.pick, "picked": r.picked, "placed": r.placed, "failed": r.failed or "", "retries": r.retries,
                 "failure": r.failure or "", "attempts": r.attempts, "place_attempts": r.place_attempts,
                 "t_arrived_s": r.t_arrived_s}
                for r in self.mission.records
            ],
        }

    def step(self, ctx: StepContext) -> dict[str, dict]:
        reason = self._stop_reason(ctx)
        if (reason == UNTRACKED) != (self.stop_reason == UNTRACKED):
            if reason == UNTRACKED:
                self.untracked_waits += 1
            log.info("tick %s: %s", ctx.tick, "pose not trusted: mission waits" if reason == UNTRACKED
                     else "pose trusted again: mission resumes")
        if reason == UNTRACKED:
            self.untracked_ticks += 1
        pose_msg, joints, gripper, marker = (ctx.inputs[k] for k in (keys.POSE, keys.JOINTS, keys.GRIPPER, keys.MARKER))
        if reason is not None or any(m is None for m in (pose_msg, joints, gripper, marker)):
            self.stopped_ticks += 1
            self.stop_reason = reason or "waiting for inputs"
            plan = self.last_plan or self.mission.plan()
            alpha, gamma = np.zeros(3), np.zeros((3, 3))
            return {
                keys.PLAN: self._plan_message(plan, True, self.stop_reason),
                keys.WEIGHTS: self._weights_message(alpha, gamma, 0.0),
                keys.CMD_GRIPPER: {"close": bool(plan.gripper_close)},
            }
        self.stop_reason = ""
        pose = np.array([pose_msg["x"], pose_msg["y"], pose_msg["theta"]])
        q = joints["q"]
        aligned = not self.mission.finished and marker_aligned(marker)
        obs = Observation(
            t=ctx.stamp,
            pose=pose,
            tool=tool_in_world(pose, q),
            opening=gripper["opening"],
            holding=gripper["holding"],
            marker_visible=bool(marker["visible"]),
            marker_aligned=aligned,
            w_acquisition=float(self.w[ACQUISITION]),
            unreachable_target=_unreachable_target(ctx.inputs[keys.ROUTE] if ctx.fresh(keys.ROUTE) else None),
            q=np.asarray(q, dtype=float),
            route_left=_route_left(ctx.inputs[keys.ROUTE] if ctx.fresh(keys.ROUTE) else None, pose),
            w_mobile=float(self.w[MOBILE]),
        )
        plan = self.mission.update(obs)
        self.last_plan = plan
        self._log_transitions()
        heading = self._facing(plan)
        if plan.target_present and plan.platform_target is not None:
            d_tar = float(np.linalg.norm(pose[:2] - plan.platform_target))
            # Eq. 4-6 with the heading in the pick's approach: the platform has not arrived until
            # it faces the object, and the arm stays at home while it turns (shared/dynamics/arrival.py)
            arrived = self.arrival.update(plan.platform_target, d_tar)
            if plan.phase == "approach":
                d_upper = arrival.approach_distance(d_tar, float(pose[2]), heading, arrived)
            elif arrived and plan.phase in WORKING_PHASES:
                # arrived is arrived: Mobile stays off while the arm works at the stand point, even if
                # the base is nudged past the 0.1 m threshold (a base that stopped at 9.9 cm drifted
                # over it in `reach`, Mobile came back on and turned the base 70 degrees under the
                # arm: household-table's can, "reach time-out, 20.9 cm short"); pushed 0.25 m off, the
                # latch lets go and the paper's Eq. 4 brings it back
                d_upper = 0.0
            else:
                d_upper = d_tar
            alpha, gamma = toplevel_competition(d_upper, q, self.q_home, self.params)
            alpha = hold_mobile_until_retract(alpha, gamma, self.w, self.params)
        else:
            d_tar = 0.0
            _, gamma = toplevel_competition(0.0, q, self.q_home, self.params)
            alpha = NO_TARGET_ALPHA
        comp = self.params.competition
        # Eq. 3 is symmetric under w -> -w; noise can carry a weight through 0 while it
        # is switched off. Folding to |w| keeps the published weights in [0, 1] (Fig. 6).
        self.w = np.abs(integrate_competition(
            self.w, alpha, gamma, comp.tau, ctx.dt, max_substep=comp.max_substep, noise_std=comp.noise_std, rng=ctx.rng, w_floor=comp.w_floor
        ))
        self.last_weights = self._weights_message(alpha, gamma, d_tar)
        return {
            keys.WEIGHTS: self.last_weights,
            keys.PLAN: self._plan_message(plan, False, None, heading),
            keys.CMD_GRIPPER: {"close": bool(plan.gripper_close)},
            keys.telemetry(processes.COORDINATOR, "mission"): {
                "phase": plan.phase,
                "task": -1 if plan.task is None else plan.task,
                "d_tar": d_tar,
                "marker_aligned": aligned,
                "tool_xyz": obs.tool[:3, 3].tolist(),
            },
        }

    def _log_transitions(self) -> None:
        """Every phase change, with its reason, into the log (then dropped: the log is the record)."""
        for tr in self.mission.transitions:
            name = self.scenario.tasks[tr.task].pick if tr.task < len(self.scenario.tasks) else "-"
            log.info("t=%.2f task %d (%s): %s -> %s: %s", tr.t, tr.task, name, tr.old, tr.new, tr.reason)
            self.phase_seq += 1
            change = {"seq": self.phase_seq, "t": float(tr.t), "task": int(tr.task), "pick": name,
                      "old": tr.old, "new": tr.new, "reason": tr.reason}
            self.phase_changes = (*self.phase_changes[-(PHASE_CHANGES_KEPT - 1):], change)
        self.mission.transitions.clear()

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        plan = self.last_plan or self.mission.plan()
        return {keys.PLAN: self._plan_message(plan, True, "coordinator step failed")}

    def param_declarations(self):
        return run_params.PARAMS

    def state_message(self) -> dict:
        """Phase and task, the upper level's weights, the supervisor's stop, every phase change so far."""
        plan = self.last_plan
        return {"phase": self.mission.phase, "task": self.mission.task,
                "task_name": None if plan is None or plan.task is None else self.scenario.tasks[plan.task].pick,
                "stop_reason": self.stop_reason, "weights": dict(self.last_weights),
                "phase_changes": list(self.phase_changes)}

    def health_extra(self) -> dict:
        return {"phase": self.mission.phase, "task": self.mission.task, "stopped_ticks": self.stopped_ticks, "stop_reason": self.stop_reason,
                "untracked_waits": self.untracked_waits, "untracked_ticks": self.untracked_ticks}
