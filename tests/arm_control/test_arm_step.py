"""The arm tick without a network: reaching, avoiding, retracting, singularities, safety stops.

The plant is the simulator's joint model (``sim.arm.step_arm``), which clips and
counts any command that breaks a velocity, acceleration or position limit, so
"no limit violated" is checked by a model the controller does not share.
"""

import math

import numpy as np
import pytest

from services.arm_control.config import ArmConfig
from services.arm_control.obstacles import no_obstacles
from services.arm_control.step import ArmInputs, arm_step, base_in_world, initial_state, ramp_to_stop
from shared import kinematics
from shared.geometry import rotation_log
from shared.ik import IKSolveError
from sim.arm import SimArmState as SimArm
from sim.arm import step_arm

DT = 0.05
# A forward working posture: tool 0.55 m in front of the base, pointing down.
START = np.array([0.0, -0.6, 0.0, 1.6, 0.0, -0.9, 0.0])
POSE = np.array([1.0, 2.0, 0.3])  # platform pose in the world: targets are given in the world
WORLD_T_BASE = base_in_world(POSE)


def inputs(arm, target=None, w_acq=1.0, w_ret=0.0, **kw):
    base = dict(dt=DT, q=arm.q, qd=arm.qd, joints_fresh=True, pose=POSE, tool_target=target, visual_servo=False,
                stop=False, w_acquisition=w_acq, w_retract=w_ret, weights_fresh=True)
    base.update(kw)
    return ArmInputs(**base)


def tool_world(q):
    return WORLD_T_BASE @ kinematics.tool_pose(q)


def run(config, arm, make_inputs, ticks, state=None, on_tick=None):
    """Closed loop through the simulator's joint model; returns (arm, state, commands, clip count)."""
    state = state or initial_state()
    commands, clips = [], 0
    for k in range(ticks):
        state, out = arm_step(state, make_inputs(arm), config)
        commands.append(out.qd)
        arm, counts = step_arm(arm, out.qd, DT)
        clips += sum(counts)
        if on_tick is not None and on_tick(k, arm, out):
            break
    return arm, state, np.array(commands), clips


def assert_within_limits(commands, q_trace=None):
    assert np.all(np.isfinite(commands))
    assert np.all(np.abs(commands) <= kinematics.VELOCITY_LIMITS + 1e-9)
    jumps = np.abs(np.diff(np.vstack([np.zeros(7), commands]), axis=0))
    assert np.all(jumps <= kinematics.ACCEL_LIMITS * DT + 1e-9)


def pose_errors(q, target):
    T = tool_world(q)
    return np.linalg.norm(T[:3, 3] - target[:3, 3]), math.degrees(np.linalg.norm(rotation_log(target[:3, :3] @ T[:3, :3].T)))


@pytest.mark.parametrize("seed", range(6))
def test_reaches_random_reachable_targets_within_5mm_and_1deg(seed):
    rng = np.random.default_rng(seed)
    q_goal = np.clip(START + rng.uniform(-0.6, 0.6, 7), -0.8 * kinematics.JOINT_LIMITS, 0.8 * kinematics.JOINT_LIMITS)
    target = tool_world(q_goal)
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)

    def reached(k, arm, out):
        e, r = pose_errors(arm.q, target)
        return e < 0.001 and r < 0.2

    arm, state, commands, clips = run(config, SimArm(START.copy(), np.zeros(7)), lambda a: inputs(a, target), 400, on_tick=reached)
    e, r = pose_errors(arm.q, target)
    assert e < 0.005 and r < 1.0, f"tool {e * 1000:.2f} mm, {r:.3f} deg from the target"
    assert clips == 0
    assert state.ik_failures == 0
    assert_within_limits(commands)
    assert np.all(np.abs(arm.q) < kinematics.JOINT_LIMITS)


@pytest.mark.parametrize("offset", [(0.0, 0.4, 0.0), (-0.1, 0.3, 0.2)])
def test_goes_around_a_sphere_between_tool_and_target(offset):
    T0 = tool_world(START)
    target = T0.copy()
    target[:3, 3] += offset
    centre, radius = (T0[:3, 3] + target[:3, 3]) / 2.0, 0.05  # right on the straight line
    config = ArmConfig(obstacles=no_obstacles(floor=False)._replace(spheres=np.array([[*centre, radius]])), q_home=START)
    clearance = []

    def watch(k, arm, out):
        clearance.append(np.linalg.norm(tool_world(arm.q)[:3, 3] - centre) - radius)

    arm, state, commands, clips = run(config, SimArm(START.copy(), np.zeros(7)), lambda a: inputs(a, target), 600, on_tick=watch)
    assert min(clearance) > 0.01, f"tool came within {min(clearance):.4f} m of the sphere"
    e, _ = pose_errors(arm.q, target)
    assert e < 0.005
    assert clips == 0
    assert_within_limits(commands)


def test_without_avoidance_the_same_path_would_hit_the_sphere():
    # The control of the test above: with the sphere left out the tool runs straight through it.
    T0 = tool_world(START)
    target = T0.copy()
    target[:3, 3] += (0.0, 0.4, 0.0)
    centre = (T0[:3, 3] + target[:3, 3]) / 2.0
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    closest = []
    run(config, SimArm(START.copy(), np.zeros(7)), lambda a: inputs(a, target), 200,
        on_tick=lambda k, arm, out: closest.append(np.linalg.norm(tool_world(arm.q)[:3, 3] - centre)))
    assert min(closest) < 0.025, min(closest)  # inside the 5 cm sphere


def test_retract_returns_home():
    home = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])  # robot.ARM_HOME
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=home)
    arm, state, commands, clips = run(config, SimArm(START.copy(), np.zeros(7)),
                                      lambda a: inputs(a, tool_world(START), w_acq=0.0, w_ret=1.0), 300)
    np.testing.assert_allclose(arm.q, home, atol=1e-3)
    assert np.linalg.norm(arm.qd) < 1e-3
    assert clips == 0
    assert_within_limits(commands)
    # Eq. 33 bounds the retract speed by qd_max (norm).
    assert np.max(np.linalg.norm(commands, axis=1)) <= config.tool.qd_max + 1e-9


def test_singular_stretched_arm_gives_bounded_smooth_commands():
    # Fully stretched (q = 0) and asked to go further up: the arm cannot, the commands must stay tame.
    q0 = np.zeros(7)
    target = tool_world(q0)
    target[:3, 3] += (0.0, 0.0, 0.3)
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    arm, state, commands, clips = run(config, SimArm(q0.copy(), np.zeros(7)), lambda a: inputs(a, target), 200)
    assert state.ik_failures == 0
    assert clips == 0
    assert_within_limits(commands)
    assert np.max(np.abs(commands)) < 0.5  # nothing like the blow-up of a pseudo-inverse
    # Smooth: the tick-to-tick change stays well under the acceleration limit.
    assert np.max(np.abs(np.diff(commands, axis=0))) < 0.5 * kinematics.ACCEL_LIMITS[0] * DT


def test_near_singular_wrist_target_is_still_reached():
    q0 = np.array([0.3, -0.5, 0.2, 1.2, 0.0, 0.0, 0.0])  # wrist singular (q6 = 0)
    q_goal = q0 + np.array([0.1, -0.1, 0.1, 0.1, 0.05, 0.2, 0.1])
    target = tool_world(q_goal)
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    arm, state, commands, clips = run(config, SimArm(q0.copy(), np.zeros(7)), lambda a: inputs(a, target), 300)
    e, r = pose_errors(arm.q, target)
    assert e < 0.005 and r < 1.0
    assert_within_limits(commands)


def test_visual_servo_twist_drives_the_tool_with_orientation_held():
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    twist = np.array([0.0, 0.0, 0.03])  # 3 cm/s along the approach axis (tool z)
    R0 = tool_world(START)[:3, :3]
    arm, state, commands, clips = run(
        config, SimArm(START.copy(), np.zeros(7)),
        lambda a: inputs(a, None, visual_servo=True, marker_visible=True, marker_twist=twist), 60)
    moved = tool_world(arm.q)[:3, 3] - tool_world(START)[:3, 3]
    approach = R0[:, 2]
    assert moved @ approach > 0.04  # 3 s at up to 3 cm/s, after the ramp-up
    assert np.linalg.norm(moved - (moved @ approach) * approach) < 0.003
    assert math.degrees(np.linalg.norm(rotation_log(tool_world(arm.q)[:3, :3] @ R0.T))) < 0.5


def test_lost_marker_falls_back_to_the_cartesian_target():
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    target = tool_world(START)
    target[:3, 3] += (0.05, 0.0, 0.0)
    arm = SimArm(START.copy(), np.zeros(7))
    state, out = arm_step(initial_state(), inputs(arm, target, visual_servo=True, marker_visible=False), config)
    assert out.mode == "acquire"


def _moving_state(config):
    """A controller state with the arm moving at 1 rad/s on every joint."""
    state = initial_state()
    return state.__class__(qd_cmd=np.full(7, 1.0), w_tool=state.w_tool, started=True)


@pytest.mark.parametrize(
    "change, reason",
    [
        (dict(joints_fresh=False), "joints_stale"),
        (dict(weights_fresh=False), "weights_stale"),
        (dict(w_acquisition=None), "weights_stale"),
        (dict(stop=True), "plan_stop"),
        (dict(tool_target=np.full((4, 4), np.nan)), "non_finite_input"),
    ],
)
def test_stale_stop_or_nan_ramps_the_arm_down_without_a_jump(change, reason):
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    state = _moving_state(config)
    arm = SimArm(START.copy(), np.full(7, 1.0))
    speeds = []
    for _ in range(20):
        state, out = arm_step(state, inputs(arm, tool_world(START), **change), config)
        assert out.mode == "stop" and out.reason == reason
        speeds.append(out.qd.copy())
    speeds = np.array(speeds)
    steps = np.abs(np.diff(np.vstack([np.full(7, 1.0), speeds]), axis=0))
    assert np.all(steps <= kinematics.ACCEL_LIMITS * DT + 1e-12)  # ramped at the acceleration limit
    assert np.all(speeds[-1] == 0.0)  # and stopped (1 rad/s needs 4 ticks at 5.2 rad/s²)
    if reason in ("joints_stale", "weights_stale"):
        assert state.stale_stops == 20
    if reason == "non_finite_input":
        assert state.nan_stops == 20


def test_ik_failure_commands_zero_through_the_ramp_and_is_counted(monkeypatch):
    import services.arm_control.step as step_module

    def failing(problem, solver="box"):
        raise IKSolveError("forced for the test", status="test", problem=problem)

    monkeypatch.setattr(step_module, "solve_problem", failing)
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=START)
    state = _moving_state(config)
    arm = SimArm(START.copy(), np.full(7, 1.0))
    state, out = arm_step(state, inputs(arm, tool_world(START)), config)
    assert state.ik_failures == 1 and out.telemetry["ik_failures"] == 1
    np.testing.assert_allclose(out.qd, 1.0 - kinematics.ACCEL_LIMITS * DT)  # toward zero, at the limit


def test_fusion_eq2_scales_the_two_behaviours():
    home = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])
    config = ArmConfig(obstacles=no_obstacles(floor=False), q_home=home)
    # Near home Eq. 33 asks for lambda * dq = 0.05 rad/s per joint, inside the acceleration box.
    arm = SimArm(home + 0.05, np.zeros(7))
    state = initial_state()
    full = arm_step(state, inputs(arm, None, w_acq=0.0, w_ret=1.0), config)[1].qd
    half = arm_step(state, inputs(arm, None, w_acq=0.0, w_ret=0.5), config)[1].qd
    none = arm_step(state, inputs(arm, None, w_acq=0.0, w_ret=0.0), config)[1].qd
    np.testing.assert_allclose(full, -0.05 * config.tool.lambda_retract, atol=1e-12)
    np.testing.assert_allclose(half, 0.5 * full, atol=1e-12)
    np.testing.assert_allclose(none, 0.0, atol=1e-12)


def test_ramp_to_stop_never_overshoots_zero():
    qd = np.array([0.1, -0.1, 2.0, -2.0, 0.0, 0.26, -0.27])
    out = ramp_to_stop(qd, 0.05, np.full(7, 5.0))
    np.testing.assert_allclose(out, [0.0, 0.0, 1.75, -1.75, 0.0, 0.01, -0.02], atol=1e-12)


FORWARD_HOME = np.array([0.0, -0.3, 0.0, 2.0, 0.0, -0.8, 0.0])  # tool 0.42 m in front of the base, pointing down


def _approach_pose(position, approach_xy):
    """Horizontal approach along approach_xy, fingers closing horizontally (tool x down)."""
    a = np.array([approach_xy[0], approach_xy[1], 0.0]) / np.linalg.norm(approach_xy)
    x = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(a, x), a, position
    return T


@pytest.mark.parametrize("seed", range(3))
def test_reaches_a_pregrasp_over_the_paper_table_from_a_forward_home(seed):
    # The platform stands 0.78-0.95 m from the bottle (services/coordinator/grasping.py does so);
    # the pre-grasp is 10 cm before the bottle's middle, 12 cm above the table top, with the
    # paper scenario's table, box, pillar, walls and floor as obstacles.
    from services.arm_control.obstacles import world_obstacles
    from shared.scenario import DEFAULT_SCENARIO, load_scenario

    sc = load_scenario(DEFAULT_SCENARIO)
    bottle = sc.object("bottle").position
    rng = np.random.default_rng(seed)
    yaw, dist = rng.uniform(-0.4, 0.4), rng.uniform(0.78, 0.95)
    pose = np.array([bottle[0] - dist * math.cos(yaw), bottle[1] - dist * math.sin(yaw), yaw + rng.uniform(-0.1, 0.1)])
    approach = bottle[:2] - pose[:2]
    grasp = bottle + np.array([0.0, 0.0, 0.12])
    target = _approach_pose(grasp - 0.10 * np.append(approach / np.linalg.norm(approach), 0.0), approach)
    config = ArmConfig(obstacles=world_obstacles(sc), q_home=FORWARD_HOME)
    world_T_base = base_in_world(pose)
    arm, state = SimArm(FORWARD_HOME.copy(), np.zeros(7)), initial_state()
    clips = 0
    for _ in range(300):
        state, out = arm_step(state, inputs(arm, target, pose=pose), config)
        arm, counts = step_arm(arm, out.qd, DT)
        clips += sum(counts)
    T = world_T_base @ kinematics.tool_pose(arm.q)
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 0.005
    assert math.degrees(np.linalg.norm(rotation_log(target[:3, :3] @ T[:3, :3].T))) < 1.0
    assert clips == 0 and state.ik_failures == 0


def _hold_near_the_table(held, target_xyz):
    """300 ticks toward a horizontal tool pose at ``target_xyz`` over or beside the paper table,
    holding ``held`` (ArmInputs.held) or nothing; returns the final tool pose in the world."""
    from services.arm_control.obstacles import world_obstacles
    from services.coordinator import grasping
    from shared.scenario import DEFAULT_SCENARIO, load_scenario

    sc = load_scenario(DEFAULT_SCENARIO)
    pose = np.array([3.0, 3.0, 0.0])
    target = grasping.approach_frame(target_xyz, [1.0, 0.0])
    config = ArmConfig(obstacles=world_obstacles(sc), q_home=FORWARD_HOME)
    arm, state = SimArm(FORWARD_HOME.copy(), np.zeros(7)), initial_state()
    for _ in range(300):
        state, out = arm_step(state, inputs(arm, target, pose=pose, held=held), config)
        arm, _ = step_arm(arm, out.qd, DT)
    return base_in_world(pose) @ kinematics.tool_pose(arm.q), target


# A bottle (r 3 cm) held 12.5 cm above its base: the lowest sphere of radius r on its axis, tool frame.
HELD_BOTTLE = np.array([0.125 - 0.03, 0.0, 0.0, 0.03])
TABLE_TOP = 0.75  # the paper table, near edge x = 3.6


def test_the_held_object_is_part_of_the_tool_and_kept_off_the_table_edge():
    # Tool 2 cm before the table edge, 10 cm above its top: the held bottle's lower part would
    # overlap the table. Without the held object the arm goes there; with it, the bottle is kept clear.
    where = [3.58, 3.0, TABLE_TOP + 0.10]
    T_free, _ = _hold_near_the_table(None, where)
    T_held, _ = _hold_near_the_table(HELD_BOTTLE, where)
    bottom = lambda T: (T[:3, :3] @ HELD_BOTTLE[:3] + T[:3, 3])[2] - HELD_BOTTLE[3]  # noqa: E731
    assert bottom(T_free) < TABLE_TOP - 0.02  # it would be in the table
    assert bottom(T_held) > TABLE_TOP + 0.01


def test_the_surface_under_a_place_does_not_push_the_held_object_away():
    # The place pose holds the bottle's base 1.5 cm over the table top (the table supports the
    # target): the arm goes all the way there, the held object included.
    T, target = _hold_near_the_table(HELD_BOTTLE, [3.72, 3.0, TABLE_TOP + 0.125 + 0.015])
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 0.003
