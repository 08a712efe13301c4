"""The coordinator service: the upper level of the paper (Eq. 3-7), task sequencing, safety.

Inputs: state/pose, sensor/joints, sensor/gripper, perception/marker.
Outputs: coord/weights, coord/plan, cmd/gripper, telemetry/coordinator/*.

Safety supervisor: every watched service must hold its liveliness token and
every input must be fresh; otherwise the plan carries ``stop = true`` (the
controllers ramp to zero), the weights and the mission are frozen, and motion
resumes only when everything is back.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from shared import robot
from shared.dynamics.competitive import integrate_competition
from shared.dynamics.params import TopLevelParams
from shared.dynamics.toplevel import ACQUISITION, MOBILE, RETRACT, toplevel_competition
from shared.kinematics import tool_pose
from shared.runtime import Input, Service, StepContext
from shared.scenario import DEFAULT_SCENARIO, load_scenario

from services.coordinator.alignment import MarkerAlignment
from services.coordinator.mission import Mission, Observation
from services.coordinator.recorder import RunRecorder

WATCHED = ("sim", "localization", "perception", "platform_control", "arm_control")
# No target (mission done): the arm retracts and the platform has nothing to reach.
NO_TARGET_ALPHA = np.array([-1.0, -1.0, 1.0])


def tool_in_world(pose_xyt, q) -> np.ndarray:
    """Tool pose (4x4, world) from the estimated platform pose and the joint angles."""
    T = robot.platform_to_world(*pose_xyt) @ robot.arm_base_in_platform() @ tool_pose(q)
    return T


class Coordinator(Service):
    """Upper-level competitive dynamics (Eq. 3-7), task sequencing and the safety supervisor."""

    name = "coordinator"
    inputs = {
        "state/pose": Input(),
        "sensor/joints": Input(),
        "sensor/gripper": Input(),
        "perception/marker": Input(),
    }

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--scenario", default=None, help="scenario file (env MOBMAN_SCENARIO; default: the bundled paper scenario)")
        parser.add_argument("--watch", default=",".join(WATCHED), help="services whose liveliness the supervisor requires")
        parser.add_argument("--out", default=None, help="record the run and write its outputs (metrics.json, timeline.csv, figures) here")
        parser.add_argument("--exit-when-done", action="store_true",
                            help="with --out: exit once the outputs are written (0 success, 1 failure)")

    def __init__(self, settings):
        super().__init__(settings)
        path = settings.args.scenario or DEFAULT_SCENARIO
        self.scenario = load_scenario(path)
        self.params = TopLevelParams()
        self.q_home = np.asarray(self.scenario.robot.arm_home, dtype=float)
        self.mission = Mission(self.scenario)
        self.alignment = MarkerAlignment()
        self.watched = tuple(s for s in settings.args.watch.split(",") if s)
        self.w = np.array([0.1, 0.1, 0.1])  # Mobile, Acquisition, Retract: small, the dynamics decide
        self.stopped_ticks = 0
        self.stop_reason = "starting"
        self.last_plan = None
        self.out = Path(settings.args.out) if settings.args.out else None
        self.exit_when_done = bool(settings.args.exit_when_done)
        self.recorder = RunRecorder(self.scenario) if self.out else None
        self._node = None
        self._writing: threading.Thread | None = None
        self._started_wall = time.monotonic()

    def on_start(self, node) -> None:
        """With --out, listen to the run (ground truth included: for the report, never for control)."""
        self._node = node
        if self.recorder is not None:
            for key in RunRecorder.KEYS:
                node.bus.subscribe(key, self.recorder.on_message)

    def _maybe_write_outputs(self, ctx: StepContext) -> None:
        if self.recorder is None or self._writing is not None:
            return
        truth_t = (self.recorder.last_truth or {}).get("t", 0.0)
        if self.mission.finished:
            ended_by = "done"
        elif truth_t >= self.scenario.max_time:
            ended_by = "max_time"
        else:
            return

        def write():
            wall = time.monotonic() - self._started_wall
            metrics = self.recorder.write(self.out, wall, ended_by)
            self._node.log.info("run outputs in %s: success=%s (%s)", self.out, metrics["success"], ended_by)
            self.exit_code = 0 if metrics["success"] else 1
            if self.exit_when_done:
                self._node.stopping.set()

        # plotting takes seconds: never inside the control step
        self._writing = threading.Thread(target=write, name="run-outputs", daemon=True)
        self._writing.start()

    # -- supervisor ------------------------------------------------------------
    def _stop_reason(self, ctx: StepContext) -> str | None:
        missing = [s for s in self.watched if s not in ctx.alive]
        if missing:
            return "not alive: " + ",".join(missing)
        stale = ctx.stale()
        if stale:
            return "stale: " + ",".join(stale)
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

    def _plan_message(self, plan, stop: bool, reason: str | None) -> dict:
        return {
            "phase": plan.phase,
            "task": plan.task,
            "task_name": None if plan.task is None else self.scenario.tasks[plan.task].pick,
            "platform_target": plan.platform_target,
            "tool_target": plan.tool_target,
            "visual_servo": bool(plan.visual_servo and not stop),
            "stop": stop,
            "stop_reason": reason or "",
            "tasks": [
                {"pick": r.pick, "picked": r.picked, "placed": r.placed, "failed": r.failed or "", "retries": r.retries}
                for r in self.mission.records
            ],
        }

    def step(self, ctx: StepContext) -> dict[str, dict]:
        self._maybe_write_outputs(ctx)
        reason = self._stop_reason(ctx)
        pose_msg, joints, gripper, marker = (ctx.inputs[k] for k in self.inputs)
        if reason is not None or any(m is None for m in (pose_msg, joints, gripper, marker)):
            self.stopped_ticks += 1
            self.stop_reason = reason or "waiting for inputs"
            plan = self.last_plan or self.mission.plan()
            alpha, gamma = np.zeros(3), np.zeros((3, 3))
            return {
                "coord/plan": self._plan_message(plan, True, self.stop_reason),
                "coord/weights": self._weights_message(alpha, gamma, 0.0),
                "cmd/gripper": {"close": bool(plan.gripper_close)},
            }
        self.stop_reason = ""
        pose = np.array([pose_msg["x"], pose_msg["y"], pose_msg["theta"]])
        q = joints["q"]
        aligned = self.alignment.aligned(marker, self.mission._object() if not self.mission.finished else None)
        obs = Observation(
            t=ctx.stamp,
            pose=pose,
            tool=tool_in_world(pose, q),
            opening=gripper["opening"],
            holding=gripper["holding"],
            marker_visible=bool(marker["visible"]),
            marker_aligned=aligned,
            w_acquisition=float(self.w[ACQUISITION]),
        )
        plan = self.mission.update(obs)
        self.last_plan = plan
        if plan.target_present and plan.platform_target is not None:
            d_tar = float(np.linalg.norm(pose[:2] - plan.platform_target))
            alpha, gamma = toplevel_competition(d_tar, q, self.q_home, self.params)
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
        return {
            "coord/weights": self._weights_message(alpha, gamma, d_tar),
            "coord/plan": self._plan_message(plan, False, None),
            "cmd/gripper": {"close": bool(plan.gripper_close)},
            "telemetry/coordinator/mission": {
                "phase": plan.phase,
                "task": -1 if plan.task is None else plan.task,
                "d_tar": d_tar,
                "marker_aligned": aligned,
                "tool_xyz": obs.tool[:3, 3].tolist(),
            },
        }

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        plan = self.last_plan or self.mission.plan()
        return {"coord/plan": self._plan_message(plan, True, "coordinator step failed")}

    def health_extra(self) -> dict:
        return {"phase": self.mission.phase, "task": self.mission.task, "stopped_ticks": self.stopped_ticks, "stop_reason": self.stop_reason}
