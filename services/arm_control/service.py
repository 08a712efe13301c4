"""The arm control service: the shell around ``arm_step``.

Inputs: sensor/joints (tick k), state/pose, coord/plan, coord/weights (tick
k − 1: the coordinator's previous decision, so the arm never waits on the
coordinator within a tick) and perception/marker (k − 1, optional).
Outputs every step: cmd/arm {qd} and telemetry/arm_control/tool.
"""

from __future__ import annotations

import logging

import numpy as np

from services.arm_control import params as run_params
from services.arm_control.config import ArmConfig
from services.arm_control.exceptions import ArmConfigError
from services.arm_control.obstacles import world_obstacles
from services.arm_control.step import (
    ArmInputs,
    ArmState,
    arm_step,
    initial_state,
    ramp_to_stop,
)
from shared import keys, kinematics, processes
from shared.ik import SOLVERS
from shared.runtime import Input, Service, StepContext
from shared.visual_servo import PoseHistory, compensated_offset, servo_law

log = logging.getLogger("mobman.arm_control")

# realtime: the coordinator's messages may be a little older than the joints; 0.3 s is
# six periods at 20 Hz, still far shorter than a ramped stop from full speed.
COORD_MAX_AGE = 0.3  # s


def parse_home(text: str) -> np.ndarray:
    """Seven comma-separated joint angles [rad]. Raises ArmConfigError."""
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError as exc:
        raise ArmConfigError(f"--arm-home {text!r}: expected 7 comma-separated numbers") from exc
    if values.shape != (7,):
        raise ArmConfigError(f"--arm-home {text!r}: expected 7 numbers, got {values.size}")
    return values


def held_point(scenario, gripper: dict | None) -> np.ndarray | None:
    """The held object as (4,) [x, y, z, radius]: the centre of a sphere of its radius resting on its
    base, in the tool frame, for the side grasp the coordinator makes (tool x down, the tool centre
    point ``marker_height`` above the base, shared/robot.py); None when nothing is held."""
    name = None if gripper is None else gripper.get("holding")
    if not name:
        return None
    try:
        obj = scenario.object(name)
    except (KeyError, ValueError):
        return None  # not a scenario object: nothing known about its size
    r = obj.footprint_radius  # a box: its half diagonal
    return np.array([obj.grasp_height - r, 0.0, 0.0, r])


def servo_twist_now(marker: dict, history: PoseHistory) -> np.ndarray | None:
    """The visual-servo twist toward the goal the marker's frame saw, from the tool pose now.

    Perception's ``twist`` assumes the tool is where it was when the frame was taken; by the time
    it arrives the tool has moved (one tick in lockstep, up to seconds through a real camera on a
    loaded machine), and applying it anyway overshoots. With the frame's stamp and offset, the goal
    is fixed where the frame saw it (shared/visual_servo.py). The tool now is the history's newest
    reading (this tick's, recorded before). None: the frame is older than the pose history, or there
    is no reading yet (it must not be used). A message without the offset (an older perception)
    gives its twist unchanged.
    """
    offset, gains, stamp = marker.get("offset"), marker.get("gains"), marker.get("frame_stamp")
    if offset is None or gains is None or stamp is None or marker.get("max_speed") is None:
        return np.asarray(marker["twist"], dtype=float)
    T_frame, T_now = history.at(float(stamp)), history.latest()
    if T_frame is None or T_now is None:
        return None
    offset_now = compensated_offset(np.asarray(offset, dtype=float), T_frame, T_now)
    twist, _ = servo_law(offset_now, np.asarray(gains, dtype=float), float(marker["max_speed"]))
    return twist


def arm_inputs(ctx: StepContext, scenario=None, history: PoseHistory | None = None) -> ArmInputs:
    """The validated bus messages of this step as plain arrays (None where nothing came).

    ``history``: the tool poses of the joint readings so far, for the servo's latency
    compensation; None takes perception's twist as it is."""
    joints = ctx.inputs.get(keys.JOINTS)
    pose = ctx.inputs.get(keys.POSE)
    plan = ctx.inputs.get(keys.PLAN)
    weights = ctx.inputs.get(keys.WEIGHTS)
    marker = ctx.inputs.get(keys.MARKER)
    plan_fresh = plan is not None and ctx.fresh(keys.PLAN)
    marker_fresh = marker is not None and ctx.fresh(keys.MARKER)
    twist = None
    if marker_fresh:
        twist = np.asarray(marker["twist"], dtype=float) if history is None else servo_twist_now(marker, history)
    return ArmInputs(
        dt=float(ctx.dt),
        q=None if joints is None else np.asarray(joints["q"], dtype=float),
        qd=None if joints is None else np.asarray(joints["qd"], dtype=float),
        joints_fresh=joints is not None and ctx.fresh(keys.JOINTS),
        pose=None if pose is None else np.array([pose["x"], pose["y"], pose["theta"]], dtype=float),
        tool_target=None if not plan_fresh or plan.get("tool_target") is None else np.asarray(plan["tool_target"], dtype=float),
        visual_servo=bool(plan_fresh and plan.get("visual_servo")),
        # A stale plan only drops the target (the arm holds); its stop flag stays in force.
        stop=bool(plan is not None and plan.get("stop", False)),
        w_acquisition=None if weights is None else float(weights["w_acquisition"]),
        w_retract=None if weights is None else float(weights["w_retract"]),
        weights_fresh=weights is not None and ctx.fresh(keys.WEIGHTS),
        marker_visible=bool(marker_fresh and marker.get("visible") and twist is not None),
        marker_twist=twist,
        held=None if scenario is None else held_point(scenario, ctx.inputs.get(keys.GRIPPER)),
    )


class ArmControl(Service):
    """Manipulator control (paper §IV): tool behaviours, QP IK, retract, fusion Eq. 2."""

    name = "arm_control"
    needs_scenario = True  # obstacles and arm_home
    inputs = {
        keys.JOINTS: Input(),
        keys.POSE: Input(lag=1, max_age=COORD_MAX_AGE),
        keys.PLAN: Input(lag=1, max_age=COORD_MAX_AGE),
        keys.WEIGHTS: Input(lag=1, max_age=COORD_MAX_AGE),
        # optional (the arm runs without perception), but waited for while perception runs: a marker
        # that came late must not change a lockstep run (same seed, same timeline)
        keys.MARKER: Input(lag=1, required=False, max_age=COORD_MAX_AGE, producer=processes.PERCEPTION),
        keys.GRIPPER: Input(lag=1, required=False, producer=processes.SIM),  # what is held: part of the tool (docs/arm.md §4)
    }

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--arm-home", default=None, help="retract configuration, 7 comma-separated rad (default: the scenario's)")
        parser.add_argument("--ik-solver", default="box", choices=sorted(SOLVERS), help="QP backend of the IK (default: box, the fast path)")

    def __init__(self, settings):
        super().__init__(settings)
        args = settings.args
        scenario = settings.scenario
        home = parse_home(args.arm_home) if args.arm_home else np.asarray(scenario.robot.arm_home, dtype=float)
        self.scenario = scenario
        self.config = ArmConfig(obstacles=world_obstacles(scenario), q_home=home, ik_solver=args.ik_solver)
        self.state: ArmState = initial_state()
        self.tool_history = PoseHistory(span=3.0)  # where the tool was, for frames that arrive late
        self.frames_too_old = 0
        self.last_reason = ""
        self.last_q: list[float] | None = None
        self.last_target: list[float] | None = None
        self.last_mode = ""
        self.last_telemetry: dict = {}
        log.info("scenario %s: %d obstacle solids, home %s, IK solver %s", scenario.name, self.config.obstacles.count,
                 np.round(home, 3).tolist(), args.ik_solver)

    def record_tool_pose(self, joints: dict | None) -> None:
        if joints is None:
            return
        q = np.asarray(joints["q"], dtype=float)
        if q.shape == (7,) and np.all(np.isfinite(q)):
            self.tool_history.add(float(joints["stamp"]), kinematics.tool_pose(q))

    def step(self, ctx: StepContext) -> dict[str, dict]:
        self.record_tool_pose(ctx.inputs.get(keys.JOINTS))
        inputs = arm_inputs(ctx, self.scenario, self.tool_history)
        marker = ctx.inputs.get(keys.MARKER)
        if ctx.fresh(keys.MARKER) and marker is not None and marker.get("visible") and inputs.marker_twist is None:
            self.frames_too_old += 1
            if self.frames_too_old in (1, 10, 100) or self.frames_too_old % 1000 == 0:
                log.warning("marker frame older than the %.1f s tool-pose history: not servoed (%d so far)",
                            self.tool_history.span, self.frames_too_old)
        self.state, out = arm_step(self.state, inputs, self.config, ctx.rng)
        self.last_q = None if inputs.q is None else inputs.q.tolist()
        self.last_target = None if inputs.tool_target is None else inputs.tool_target.tolist()
        self.last_mode, self.last_telemetry = out.mode, out.telemetry
        if out.reason != self.last_reason:
            if out.reason:
                log.warning("stopping the arm: %s", out.reason)
            else:
                log.info("arm running (%s)", out.mode)
            self.last_reason = out.reason
        return {keys.CMD_ARM: {"qd": out.qd}, keys.telemetry("arm_control", "tool"): out.telemetry}

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        """After an unexpected error: ramp the last command toward zero, never a jump."""
        qd = ramp_to_stop(self.state.qd_cmd, float(ctx.dt) if ctx.dt > 0 else 0.05, self.config.ik.accel_limits)
        self.state = ArmState(qd_cmd=qd, w_tool=self.state.w_tool, ik_failures=self.state.ik_failures,
                              nan_stops=self.state.nan_stops, stale_stops=self.state.stale_stops)
        return {keys.CMD_ARM: {"qd": qd}}

    def param_declarations(self):
        return run_params.PARAMS

    def state_message(self) -> dict:
        """Joint angles, the tool target, the mode (which behaviours act) and their weights."""
        st = self.state
        return {"q": self.last_q, "tool_target": self.last_target, "mode": self.last_mode, "reason": self.last_reason,
                "w_tar": float(st.w_tool[0]), "w_obs": float(st.w_tool[1]), "qd_cmd": np.asarray(st.qd_cmd).tolist(),
                "last_tick": dict(self.last_telemetry)}

    def health_extra(self) -> dict:
        return {"ik_failures": self.state.ik_failures, "nan_stops": self.state.nan_stops,
                "stale_stops": self.state.stale_stops, "servo_frames_too_old": self.frames_too_old}
