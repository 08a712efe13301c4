"""World: FK tool pose, movers, gripper grasp/hold/release, collisions, timeout, command ages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared import robot
from sim import gripper as gm
from sim.world import MOVER_YIELD_GAP, Commands, World, mover_positions
from tests.sim.scenario_helpers import base_dict, build

DT = 0.05


def world_of(data=None, **robot_overrides) -> World:
    data = data or base_dict()
    data["robot"].update(robot_overrides)
    return World.from_scenario(build(data))


def test_tool_pose_at_zero_is_the_stretched_arm_straight_up():
    w = world_of(start=[2.0, 1.0, 0.7], arm_home=[0.0] * 7)
    length = 0.3105 + 0.4 + 0.39 + 0.078 + robot.TOOL_OFFSET
    c, s = math.cos(0.7), math.sin(0.7)
    expected = [2.0 + c * robot.ARM_MOUNT[0], 1.0 + s * robot.ARM_MOUNT[0], robot.ARM_MOUNT[2] + length]
    np.testing.assert_allclose(w.tool_pose()[:3, 3], expected, atol=1e-12)


def test_tool_pose_with_the_shoulder_at_90_degrees_by_hand():
    # DH frame 1 has z along -y of the base, so +q2 tilts the arm towards -x of the base by 90 deg:
    # the tool sits at (-(0.4 + 0.39 + 0.078 + TOOL_OFFSET), 0, 0.3105) in the arm base.
    w = world_of(start=[2.0, 1.0, math.pi / 2], arm_home=[0.0, math.pi / 2, 0, 0, 0, 0, 0])
    reach = 0.4 + 0.39 + 0.078 + robot.TOOL_OFFSET
    # Platform turned by 90 deg: base x -> world y.
    expected = [2.0, 1.0 + robot.ARM_MOUNT[0] - reach, robot.ARM_MOUNT[2] + 0.3105]
    T = w.tool_pose()
    np.testing.assert_allclose(T[:3, 3], expected, atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)  # approach along the arm


def test_movers_walk_back_and_forth_and_stop_without_loop():
    data = base_dict()
    data["movers"] = [
        {"radius": 0.25, "speed": 0.5, "waypoints": [[6.0, 1.0], [6.0, 5.0]], "loop": True},
        {"radius": 0.25, "speed": 1.0, "waypoints": [[1.0, 5.0], [2.0, 5.0], [2.0, 4.0]], "loop": False},
        {"radius": 0.2, "speed": 1.0, "waypoints": [[7.0, 5.0]]},
    ]
    sc = build(data)
    np.testing.assert_allclose(mover_positions(sc, 0.0), [[6.0, 1.0], [1.0, 5.0], [7.0, 5.0]])
    np.testing.assert_allclose(mover_positions(sc, 4.0)[0], [6.0, 3.0])
    np.testing.assert_allclose(mover_positions(sc, 12.0)[0], [6.0, 3.0])  # on the way back
    np.testing.assert_allclose(mover_positions(sc, 16.0)[0], [6.0, 1.0])  # one full loop
    np.testing.assert_allclose(mover_positions(sc, 1.5)[1], [2.0, 4.5])
    np.testing.assert_allclose(mover_positions(sc, 50.0)[1], [2.0, 4.0])  # stays at the end
    np.testing.assert_allclose(mover_positions(sc, 50.0)[2], [7.0, 5.0])


def test_a_mover_waits_for_the_robot_instead_of_walking_into_it():
    # A person walking down x = 1.0 straight at the robot standing at (1.0, 3.0).
    data = base_dict()
    data["movers"] = [{"radius": 0.25, "speed": 0.5, "waypoints": [[1.0, 5.5], [1.0, 0.5]], "loop": False}]
    w = World.from_scenario(build(data))
    for _ in range(200):  # 10 s: without waiting it would have walked 5 m, through the robot
        w.step(Commands(), DT)
        assert not w.collision
    y = w.movers()[0, 1]
    gap = y - 3.0 - robot.FOOTPRINT_RADIUS - 0.25
    assert 0.0 < gap <= MOVER_YIELD_GAP + 1e-9 and w.counters.mover_waits > 100
    # The robot drives off along +x: the way is free and the mover walks on to its last waypoint.
    u = 0.5 / (math.pi * robot.WHEEL_DIAMETER)
    for _ in range(80):
        w.step(Commands(wheels=(u, u)), DT)
    for _ in range(200):
        w.step(Commands(wheels=(0.0, 0.0)), DT)
    np.testing.assert_allclose(w.movers()[0], [1.0, 0.5])
    assert w.counters.collisions == 0


def _object_at_home_tool(data):
    """Put the bottle so its axis passes through the home tool point (behind the robot)."""
    w = World.from_scenario(build(data))
    tcp = w.tool_pose()[:3, 3]
    # Its top 5 cm above the tool point: the gripper closes on it from above without the wrist touching it.
    data["objects"][0]["position"] = [float(tcp[0]), float(tcp[1]), float(tcp[2] - 0.2)]
    data["tasks"] = []
    return World.from_scenario(build(data))


def test_grasp_hold_move_and_release_onto_the_floor():
    w = _object_at_home_tool(base_dict())
    start_obj = w.objects["bottle"].copy()
    ticks = 0
    while w.gripper.holding is None and ticks < 40:
        w.step(Commands(close=True), DT)
        ticks += 1
    events = w.drain_events()
    assert w.gripper.holding == "bottle"
    assert [e["kind"] for e in events] == ["grasp"]
    # 0.068 -> 0.06 m at 0.08 m/s takes 0.1 s: two ticks.
    assert ticks == 2 and w.gripper.opening == pytest.approx(0.06)
    # Drive forward 1 s: the bottle moves with the tool.
    u = 0.4 / (math.pi * robot.WHEEL_DIAMETER)
    for _ in range(20):
        w.step(Commands(wheels=(u, u)), DT)
    moved = w.objects["bottle"] - start_obj
    assert moved[0] > 0.2 and abs(moved[2]) < 0.02
    tcp = w.tool_pose()[:3, 3]
    assert np.linalg.norm(w.objects["bottle"][:2] - tcp[:2]) < 1e-9
    # Open: released, falls to the floor.
    for _ in range(5):
        w.step(Commands(wheels=(0.0, 0.0), close=False), DT)
    events = [e for e in w.drain_events() if e["kind"] == "release"]
    assert len(events) == 1 and events[0]["object"] == "bottle"
    assert w.gripper.holding is None and w.objects["bottle"][2] == 0.0
    assert events[0]["position"][2] == 0.0


def test_release_over_a_table_rests_on_its_top():
    data = base_dict()
    # A low table behind the robot, under the home tool point.
    w0 = World.from_scenario(build(data))
    tcp = w0.tool_pose()[:3, 3]
    data["obstacles"].append({"shape": "box", "center": [float(tcp[0]), float(tcp[1])], "size": [0.16, 0.16],
                              "height": 0.5})
    data["robot"]["start"] = [1.0, 3.0, 0.0]
    # Held 15 cm above the table top (a scenario may start an object in the air).
    data["objects"][0]["position"] = [float(tcp[0]), float(tcp[1]), 0.65]
    data["tasks"] = []
    w = World.from_scenario(build(data))
    w.step(Commands(close=True), DT)
    w.step(Commands(close=True), DT)
    assert w.gripper.holding == "bottle"
    w.step(Commands(close=False), DT)
    assert w.gripper.holding is None
    assert w.objects["bottle"][2] == 0.5


def test_an_object_as_wide_as_the_stroke_is_released_when_fully_open():
    data = base_dict()
    w0 = _object_at_home_tool(data)
    data["objects"][0]["position"] = [float(v) for v in w0.objects["bottle"]]
    data["objects"][0]["radius"] = robot.GRIPPER_MAX_OPENING / 2.0 - 0.0005  # 1 mm narrower than the stroke
    w = World.from_scenario(build(data))
    w.step(Commands(close=True), DT)
    assert w.gripper.holding == "bottle"
    for _ in range(3):
        w.step(Commands(close=False), DT)
    assert w.gripper.holding is None and w.gripper.opening == robot.GRIPPER_MAX_OPENING
    assert [e["kind"] for e in w.drain_events()].count("release") == 1


def test_closing_on_nothing_closes_fully_without_a_grasp():
    w = world_of()
    for _ in range(20):
        w.step(Commands(close=True), DT)
    assert w.gripper.opening == 0.0 and w.gripper.holding is None
    assert not [e for e in w.drain_events() if e["kind"] == "grasp"]


def test_between_fingers_needs_the_axis_near_the_tool_point_and_the_fingers_across():
    T = np.eye(4)
    T[:3, 3] = [1.0, 1.0, 0.8]
    obj = gm.Graspable(np.array([1.0, 1.0 + robot.GRIPPER_TOLERANCE * 0.5, 0.7]), 0.03, 0.25)
    assert gm.between_fingers(T, obj)
    far = gm.Graspable(np.array([1.0, 1.0 + robot.GRIPPER_TOLERANCE * 1.5, 0.7]), 0.03, 0.25)
    assert not gm.between_fingers(T, far)
    below = gm.Graspable(np.array([1.0, 1.0, 0.3]), 0.03, 0.25)
    assert not gm.between_fingers(T, below)
    vertical_fingers = T.copy()
    vertical_fingers[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # tool y along world z
    assert not gm.between_fingers(vertical_fingers, obj)


def test_driving_into_the_table_is_a_collision_event_and_flag():
    w = world_of()
    w.safety_layer = False  # the collision model itself (the safety layer would stop short: test_safety.py)
    assert not w.collision and w.min_platform_clearance > 0
    u = 0.8 / (math.pi * robot.WHEEL_DIAMETER)
    for _ in range(100):
        w.step(Commands(wheels=(u, u)), DT)
        if w.collision:
            break
    assert w.collision
    events = [e for e in w.drain_events() if e["kind"] == "collision"]
    assert events and events[0]["part"] == "platform" and events[0]["with"] == "obstacle[0]"
    # The table's near edge is at x = 3.6: contact once the footprint reaches it.
    assert 3.6 - robot.FOOTPRINT_RADIUS - 0.05 < w.platform.x <= 3.6 - robot.FOOTPRINT_RADIUS + 0.05
    assert w.min_platform_clearance < 0 and w.counters.collisions == 1


def test_arm_into_the_wall_is_an_arm_collision():
    # Start near the left wall facing right: the home pose reaches backwards, 0.5 m behind.
    w = world_of(start=[0.45, 3.0, 0.0])
    assert w.collision
    events = w.drain_events()
    assert any(e["kind"] == "collision" and e["with"] == "wall[3]" and e["part"] != "platform" for e in events)


def test_timeout_event_once_at_max_time():
    data = base_dict()
    data["max_time"] = 0.2
    w = World.from_scenario(build(data))
    kinds = []
    for _ in range(10):
        w.step(Commands(), DT)
        kinds += [e["kind"] for e in w.drain_events()]
    assert kinds == ["timeout"]


def test_arm_command_older_than_the_timeout_stops_the_arm():
    w = world_of()
    w.step(Commands(qd=np.full(7, 0.1)), DT)
    assert np.all(w.arm.qd > 0)
    for _ in range(int(robot.COMMAND_TIMEOUT / DT) + 3):
        w.step(Commands(), DT)
    assert np.all(w.arm.qd == 0.0)


def test_release_at_the_place_reports_the_task_placed():
    data = base_dict()
    w0 = World.from_scenario(build(data))
    tcp = w0.tool_pose()[:3, 3]
    # The task's place is on a low box right under the home tool point.
    data["obstacles"].append({"shape": "box", "center": [float(tcp[0]), float(tcp[1])], "size": [0.16, 0.16],
                              "height": 0.2})
    data["objects"][0]["position"] = [float(tcp[0]), float(tcp[1]), float(tcp[2] - 0.2)]
    data["tasks"] = [{"pick": "bottle", "place": [float(tcp[0]) + 0.03, float(tcp[1]), 0.2]}]
    w = World.from_scenario(build(data))
    for _ in range(3):
        w.step(Commands(close=True), DT)
    grasp = [e for e in w.drain_events() if e["kind"] == "grasp"]
    assert grasp and grasp[0]["task"] == 0
    w.step(Commands(close=False), DT)
    events = w.drain_events()
    release = next(e for e in events if e["kind"] == "release")
    assert release["task"] == 0 and release["place_error_m"] == pytest.approx(0.03, abs=1e-9)
    placed = [e for e in events if e["kind"] == "placed"]
    assert placed and placed[0]["task"] == 0
    assert w.open_task("bottle") is None
