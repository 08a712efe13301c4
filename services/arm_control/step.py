"""One control tick of the arm: (state, inputs) → (state, outputs). No network, no clock.

Order of a tick (docs/arm.md):

1. Safety gate: joints or weights missing/stale, ``stop`` in the plan, or a
   non-finite input → joint velocities ramp to zero at the acceleration limit.
2. Tool behaviours (Eq. 22-32, ``shared.dynamics.tool_step``) toward the
   Cartesian target, or toward the visual-servo twist, with obstacle vectors
   from the known obstacles placed with the localised pose.
3. QP IK (ref. [23], ``shared.ik``) of the desired screw, with soft tasks
   that push the elbow, forearm and wrist away from obstacles.
4. Retract in joint space (Eq. 33) and fusion (Eq. 2) with the coordinator's weights.
5. Final box: the fused command is clipped to the joint velocity box
   (velocity, acceleration and braking-to-position limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from services.arm_control.config import ArmConfig, LinkPoint
from services.arm_control.obstacles import obstacle_vectors
from shared import kinematics, robot
from shared.dynamics import (
    DynamicsError,
    fuse_joint_velocities,
    retract_velocity,
    tool_step,
)
from shared.geometry import invert
from shared.ik import IKError, PointTask, build_ik, solve_problem, velocity_box

_N_TOOL = kinematics.N_JOINTS + 1  # index of the tool in joint_frames


@dataclass(frozen=True)
class ArmState:
    """What the controller carries from tick to tick.

    Attributes:
        qd_cmd: last commanded joint velocities [rad/s] (7,).
        w_tool: tool behaviour weights [w_tar, w_obs] (2,).
        hold_rotation: tool orientation (3, 3) held while visual servoing (base frame), or None.
        started: whether a command has been computed from real joint data yet.
        ik_failures, nan_stops, stale_stops: counters.
    """

    qd_cmd: np.ndarray
    w_tool: np.ndarray
    hold_rotation: np.ndarray | None = None
    started: bool = False
    ik_failures: int = 0
    nan_stops: int = 0
    stale_stops: int = 0


def initial_state() -> ArmState:
    """At rest, both tool behaviours slightly on so Eq. 3 can grow either."""
    return ArmState(qd_cmd=np.zeros(7), w_tool=np.array([0.1, 0.1]))


class ArmInputs(NamedTuple):
    """One tick's inputs, already validated by the bus; None where nothing has come.

    Attributes:
        dt: control period [s].
        q, qd: measured joints [rad], [rad/s] (7,); joints_fresh.
        pose: localised platform pose [x, y, theta] (3,) or None.
        tool_target: desired tool pose in the world (4, 4) or None.
        visual_servo: the plan asks for visual servoing.
        stop: the plan asks for a stop.
        w_acquisition, w_retract: Eq. 2 weights or None; weights_fresh.
        marker_visible: the marker is in view (and its message is fresh).
        marker_twist: tool-frame linear velocity from perception [m/s] (3,) or None.
        held: the object in the gripper as (4,) [x, y, z, radius]: its lowest point on its axis
            in the tool frame [m] and its radius [m], or None. It is part of the tool: the
            point is kept clear of obstacles like a link point (docs/arm.md §4).
    """

    dt: float
    q: np.ndarray | None
    qd: np.ndarray | None
    joints_fresh: bool
    pose: np.ndarray | None
    tool_target: np.ndarray | None
    visual_servo: bool
    stop: bool
    w_acquisition: float | None
    w_retract: float | None
    weights_fresh: bool
    marker_visible: bool = False
    marker_twist: np.ndarray | None = None
    held: np.ndarray | None = None


class ArmOutputs(NamedTuple):
    """Command and telemetry of one tick.

    Attributes:
        qd: joint velocity command [rad/s] (7,), always within the limits.
        mode: "acquire", "servo", "hold" (no target) or "stop" (safety ramp).
        reason: why the arm is stopping ("" when not).
        telemetry: flat map of finite numbers and strings for telemetry/arm_control/tool.
    """

    qd: np.ndarray
    mode: str
    reason: str
    telemetry: dict


def ramp_to_stop(qd: np.ndarray, dt: float, accel: np.ndarray) -> np.ndarray:
    """Joint velocities one period closer to zero, by at most the acceleration limit (no jump)."""
    step = accel * dt
    return np.sign(qd) * np.maximum(np.abs(qd) - step, 0.0)


def base_in_world(pose: np.ndarray) -> np.ndarray:
    """Arm base (4, 4) in the world for a platform pose [x, y, theta]."""
    return robot.arm_base_in_world(float(pose[0]), float(pose[1]), float(pose[2]))


def _finite(*values) -> bool:
    """All entries finite: NaN and inf survive a sum, so one sum per array is enough
    (a sum overflowing to inf counts as non-finite: a stop, the safe side)."""
    total = 0.0
    for v in values:
        if v is None:
            continue
        total += float(v.sum()) if isinstance(v, np.ndarray) else float(v)
    return math.isfinite(total)


def _stop(state: ArmState, inputs: ArmInputs, config: ArmConfig, reason: str, counter: str) -> tuple[ArmState, ArmOutputs]:
    qd = ramp_to_stop(state.qd_cmd, inputs.dt if math.isfinite(inputs.dt) and inputs.dt > 0 else 0.05, config.ik.accel_limits)
    state = replace(state, qd_cmd=qd, hold_rotation=None, **{counter: getattr(state, counter) + 1} if counter else {})
    tele = {
        "mode": "stop",
        "reason": reason,
        "ik_failures": state.ik_failures,
        "nan_stops": state.nan_stops,
        "stale_stops": state.stale_stops,
        "qd_norm": float(np.linalg.norm(qd)),
    }
    return state, ArmOutputs(qd, "stop", reason, tele)


def _servo_target(T_cur: np.ndarray, twist_tool: np.ndarray, hold: np.ndarray, k_pose: float) -> np.ndarray:
    """A virtual target pose whose target screw (Section IV-A) is the servo twist with the orientation held.

    ``target_screw`` is k_pose · pose_error, so a target at p + R·twist/k_pose with
    rotation ``hold`` asks for exactly the perception twist (base frame) and
    turns the tool back to the held orientation.
    """
    T = np.eye(4)
    T[:3, :3] = hold
    T[:3, 3] = T_cur[:3, 3] + T_cur[:3, :3] @ twist_tool / k_pose
    return T


def _link_tasks(frames: np.ndarray, positions: np.ndarray, n_by_point: list, config: ArmConfig,
                link_defs: tuple[LinkPoint, ...], slack_by_point: list | None = None) -> tuple[list[PointTask], float]:
    """Soft IK tasks pushing link points out of the activation band; also the least link clearance [m].

    ``slack_by_point``: per point, (k,) metres by which each solid's band is narrower (the
    surface under the target, see ``supports``), or None."""
    tasks = []
    least = math.inf
    for j, (point, p_base, n) in enumerate(zip(link_defs, positions, n_by_point)):
        if not len(n):
            continue  # no solid near this point (the common case)
        dist = np.sqrt(np.einsum("ki,ki->k", n, n))
        true_clearance = dist - point.radius
        least = min(least, float(true_clearance.min()))
        clearance = true_clearance if slack_by_point is None else true_clearance + slack_by_point[j]
        active = clearance < config.link_activation
        if not active.any():
            continue
        push = np.zeros(3)
        for ni, di, ci in zip(n[active], dist[active], clearance[active]):
            if di > 1e-9:
                push += config.link_gain * (config.link_activation - ci) * ni / di
        speed = float(np.linalg.norm(push))
        if speed > config.link_speed_max:
            push *= config.link_speed_max / speed
        tasks.append(PointTask(kinematics.point_jacobian(frames, point.link, p_base), push, config.link_weight))
    return tasks, least


# The platform body in the arm-base frame: a vertical cylinder around the platform origin from the
# floor up to the arm mount (shared/robot.py PLATFORM_BODY_HEIGHT); the base column stands on it.
_BODY_CENTRE = -np.asarray(robot.ARM_MOUNT[:2], dtype=float)
_BODY_Z = (-robot.ARM_MOUNT[2], robot.PLATFORM_BODY_HEIGHT - robot.ARM_MOUNT[2])


def platform_body_vectors(points_base: np.ndarray) -> np.ndarray:
    """Vectors (P, 3) from the platform body's closest point to each point (P, 3), arm-base frame."""
    d = points_base[:, :2] - _BODY_CENTRE
    r = np.sqrt((d * d).sum(axis=1))
    out = np.empty_like(points_base)
    out[:, :2] = d * np.maximum(1.0 - robot.FOOTPRINT_RADIUS / np.maximum(r, 1e-12), 0.0)[:, None]
    out[:, 2] = points_base[:, 2] - np.clip(points_base[:, 2], *_BODY_Z)
    return out


def _with_platform_body(n_links: list, link_points: np.ndarray, link_defs, config: ArmConfig) -> list:
    """The link points' obstacle vectors with the platform body added where it is near:
    the arm never passes through its own base."""
    body = platform_body_vectors(link_points)
    reach = np.array([config.link_activation + p.radius for p in link_defs])
    close = (body * body).sum(axis=1) < reach * reach
    if not close.any():
        return n_links
    return [np.vstack([n, body[i:i + 1]]) if close[i] else n for i, n in enumerate(n_links)]


def supports(target_world: np.ndarray, config: ArmConfig) -> np.ndarray:
    """(K,) which solids hold up a point: it lies above their top, inside their footprint (the floor too)."""
    n = obstacle_vectors(target_world[None, :], config.solids)[0]
    return (np.abs(n[:, 0]) + np.abs(n[:, 1]) < 1e-9) & (n[:, 2] > 0.0)


def arm_step(state: ArmState, inputs: ArmInputs, config: ArmConfig, rng: np.random.Generator | None = None) -> tuple[ArmState, ArmOutputs]:
    """One control tick (Eq. 2, 22-33 and the ref. [23] IK); never raises on bad data, never exceeds a limit."""
    dt = inputs.dt
    if not (math.isfinite(dt) and dt > 0.0):
        return _stop(state, inputs, config, "bad_dt", "nan_stops")
    if inputs.q is None or inputs.qd is None or not inputs.joints_fresh:
        return _stop(state, inputs, config, "joints_stale", "stale_stops")
    if inputs.w_acquisition is None or inputs.w_retract is None or not inputs.weights_fresh:
        return _stop(state, inputs, config, "weights_stale", "stale_stops")
    if inputs.stop:
        return _stop(state, inputs, config, "plan_stop", "")
    if not _finite(inputs.q, inputs.qd, inputs.pose, inputs.tool_target, inputs.marker_twist,
                   inputs.w_acquisition, inputs.w_retract):
        return _stop(state, inputs, config, "non_finite_input", "nan_stops")

    q = np.asarray(inputs.q, dtype=float)
    qd_prev = state.qd_cmd
    if not state.started or np.abs(inputs.qd - qd_prev).max() > config.resync_threshold:
        qd_prev = np.clip(np.asarray(inputs.qd, dtype=float), -config.ik.velocity_limits, config.ik.velocity_limits)

    frames, J = kinematics.frames_and_jacobian(q)  # the one forward-kinematics pass of the tick
    T_cur = frames[_N_TOOL]
    nu_cur = J @ qd_prev

    # Obstacles and target need the platform pose; without it the arm holds (no target, no obstacles).
    T_des, has_target, mode = T_cur, False, "hold"
    hold_rotation = None
    points = config.point_weights @ frames[:, :3, 3]  # (1 + L, 3) base frame: the tool, then the link points
    link_defs = config.link_points
    if inputs.held is not None:
        # The held object's lowest point, fixed to the tool, checked like one more link point.
        held = np.asarray(inputs.held, dtype=float)
        points = np.vstack([points, T_cur[:3, :3] @ held[:3] + T_cur[:3, 3]])
        link_defs = link_defs + (LinkPoint("held_object", (), _N_TOOL, float(held[3])),)
    link_points = points[1:]
    link_slack: list | None = None
    if inputs.pose is None:
        n_tool, dist2_tool = np.zeros((0, 3)), np.zeros(0)
        n_links = [n_tool] * len(link_defs)
    else:
        world_T_base = base_in_world(inputs.pose)
        R_wb = world_T_base[:3, :3]
        n_world = obstacle_vectors(points @ R_wb.T + world_T_base[:3, 3], config.solids)  # (P, K, 3)
        n_base = n_world @ R_wb  # vectors: rotate only (Rᵀ n for each row)
        dist2 = (n_base * n_base).sum(axis=2)  # (P, K)
        # Far solids add nothing to Eq. 25-29 or to the link tasks: keep the near ones only.
        reach2 = config.point_reach2
        if len(link_defs) > len(config.link_points):
            reach2 = np.append(reach2, (config.link_activation + link_defs[-1].radius) ** 2)
        near = dist2 < reach2[:, None]
        n_tool, dist2_tool = n_base[0][near[0]], dist2[0][near[0]]
        # The solids under the tool target, once per tick (the held object and the links both ask).
        under_target = None if inputs.tool_target is None else \
            supports(np.asarray(inputs.tool_target, dtype=float)[:3, 3], config)
        if inputs.held is not None and under_target is not None:
            # The surface under the tool target (the place, or the table the object is lifted
            # from) is where the held object is meant to go: it does not repel the held object.
            near[-1] &= ~under_target
        if near[1:].any():
            n_links = [n_base[i][near[i]] for i in range(1, len(points))]
            if under_target is not None:
                # The surface under the target: the wrist and forearm must come close to it at a
                # side grasp or place; its band is narrowed to link_support_activation.
                slack = np.where(under_target, config.link_activation - config.link_support_activation, 0.0)
                link_slack = [slack[near[i]] for i in range(1, len(points))]
        else:  # the common case: every link point is clear
            n_links = [np.zeros((0, 3))] * len(link_defs)
        n_links = _with_platform_body(n_links, link_points, link_defs, config)
        if link_slack is not None:
            link_slack = [np.append(sl, np.zeros(len(n) - len(sl))) for sl, n in zip(link_slack, n_links)]
        if inputs.visual_servo and inputs.marker_visible and inputs.marker_twist is not None:
            hold_rotation = state.hold_rotation if state.hold_rotation is not None else T_cur[:3, :3].copy()
            T_des = _servo_target(T_cur, np.asarray(inputs.marker_twist, dtype=float), hold_rotation, config.tool.k_pose)
            has_target, mode = True, "servo"
        elif inputs.tool_target is not None:
            T_des = invert(world_T_base) @ np.asarray(inputs.tool_target, dtype=float)
            has_target, mode = True, "acquire"

    try:
        tool = tool_step(nu_cur, state.w_tool, T_cur, T_des, has_target, n_tool, dt, config.tool, rng)
    except DynamicsError:
        return _stop(state, inputs, config, "tool_dynamics_error", "nan_stops")
    floor = config.w_floor
    w_tool = np.array([w if abs(w) >= floor else (-floor if w < 0.0 else floor) for w in tool.w.tolist()])

    link_tasks, link_clearance = _link_tasks(frames, link_points, n_links, config, link_defs, link_slack)
    ik_failures = state.ik_failures
    box = None
    try:
        problem = build_ik(q, qd_prev, J, tool.nu_des, dt, config.ik, link_tasks)
        box = problem.lower, problem.upper  # the same box bounds the fused command below
        qd_acq = solve_problem(problem, config.ik_solver)
    except IKError:
        qd_acq = np.zeros(7)  # the final box below ramps toward it
        ik_failures += 1
    if box is None:
        box = velocity_box(q, qd_prev, dt, config.ik.joint_limits, config.ik.velocity_limits, config.ik.accel_limits)

    qd_ret = retract_velocity(q, config.q_home, config.tool.lambda_retract, config.tool.qd_max)
    qd = fuse_joint_velocities(inputs.w_acquisition, qd_acq, inputs.w_retract, qd_ret)  # Eq. 2
    qd = np.minimum(np.maximum(qd, box[0]), box[1])
    if not np.isfinite(qd).all():
        return _stop(replace(state, ik_failures=ik_failures), inputs, config, "non_finite_command", "nan_stops")

    new_state = ArmState(qd_cmd=qd, w_tool=w_tool, hold_rotation=hold_rotation, started=True, ik_failures=ik_failures,
                         nan_stops=state.nan_stops, stale_stops=state.stale_stops)  # cheaper than dataclasses.replace
    # Rotation angle from the trace (cheaper than the full log, same number).
    cos_err = (float(np.vdot(T_des[:3, :3], T_cur[:3, :3])) - 1.0) / 2.0
    rot_err = math.acos(max(-1.0, min(1.0, cos_err))) if has_target else 0.0
    w_tar, w_obs = tool.w.tolist()
    dq_home = config.q_home - q
    tele = {
        "mode": mode,
        "reason": "",
        "w_tar": w_tar,
        "w_obs": w_obs,
        "alpha_tar": float(tool.alpha[0]),
        "alpha_obs": float(tool.alpha[1]),
        "gamma_tar_obs": float(tool.gamma[0, 1]),
        "gamma_obs_tar": float(tool.gamma[1, 0]),
        "rho": float(tool.rho),
        "tool_obstacles": len(n_tool),
        "ik_failures": ik_failures,
        "nan_stops": state.nan_stops,
        "stale_stops": state.stale_stops,
        "qd_norm": math.sqrt(float(qd @ qd)),
        "retract_distance": math.sqrt(float(dq_home @ dq_home)),
    }
    if has_target and math.isfinite(tool.d_tar):
        tele["d_tar"] = float(tool.d_tar)
        tele["rot_err"] = rot_err
    if len(dist2_tool):
        tele["tool_clearance"] = math.sqrt(float(dist2_tool.min()))
    if math.isfinite(link_clearance):
        tele["link_clearance"] = link_clearance
    return new_state, ArmOutputs(qd, mode, "", tele)
