"""The held object and the robot's own body as obstacles in the simulator (issue 19)."""

import math

import numpy as np
import pytest

from shared import robot
from shared.geometry import invert
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import collisions
from sim.world import HELD_PART, PLATFORM_BODY, Commands, World

DT = 0.05


def hold_at(world: World, name: str, base_world) -> None:
    """``name`` held with its base at ``base_world`` (3,): the offset in the tool frame that puts it there."""
    offset = (invert(world.tool_pose()) @ np.append(np.asarray(base_world, dtype=float), 1.0))[:3]
    world.gripper = world.gripper._replace(opening=2 * world.scenario.object(name).radius, holding=name, held_offset=offset)
    world.close_cmd = True


def step_still(world: World) -> list[dict]:
    world.step(Commands(qd=np.zeros(7), wheels=(0.0, 0.0), close=True), DT)
    return [e for e in world.drain_events() if e["kind"] == "collision"]


def test_a_held_object_driven_down_into_the_table_is_a_collision():
    sc = load_scenario(DEFAULT_SCENARIO)
    table = sc.obstacles[0]
    world = World.from_scenario(sc)
    # The arm holds still at home; only the held bottle moves (its offset in the tool frame).
    above = np.array([table.center[0], table.center[1], table.height + 0.05])
    hold_at(world, "bottle", above)
    assert step_still(world) == [] and world.held_contact.clearance > 0.04
    assert world.objects["bottle"] == pytest.approx(above, abs=1e-3)  # it moves with the tool, as held
    hold_at(world, "bottle", above - [0.0, 0.0, 0.08])  # 3 cm into the table top
    events = step_still(world)
    assert [(e["part"], e["with"], e["object"]) for e in events] == [(HELD_PART, "obstacle[0]", "bottle")]
    assert world.held_contact.clearance < 0.0 and world.min_part_clearance["held_object"] < 0.0
    assert world.counters.collisions == 1


def test_a_held_object_swept_sideways_into_a_wall_is_a_collision():
    sc = load_scenario(DEFAULT_SCENARIO)
    world = World.from_scenario(sc)
    hold_at(world, "bottle", [0.02, 3.0, 1.0])  # 2 cm from the left wall (x = 0), radius 3 cm
    events = step_still(world)
    assert [(e["part"], e["with"]) for e in events] == [(HELD_PART, "wall[3]")]


def test_a_held_object_set_down_on_the_surface_is_resting_not_colliding():
    base = np.array([4.0, 3.0, 0.75])
    pts, radii = collisions.held_object_axis(base - [0, 0, 0.004], 0.03, 0.25)  # 4 mm into the top
    sc = load_scenario(DEFAULT_SCENARIO)
    c = collisions.arm_contact(pts, radii, np.zeros(len(pts), dtype=int), [HELD_PART], np.zeros((0, 2, 2)),
                               sc.obstacles, np.zeros((0, 2)), np.zeros(0), [], {})
    assert 0.0 < c.clearance < 0.002
    pts, radii = collisions.held_object_axis(base - [0, 0, 0.01], 0.03, 0.25)  # 1 cm into it: pressed through
    c = collisions.arm_contact(pts, radii, np.zeros(len(pts), dtype=int), [HELD_PART], np.zeros((0, 2, 2)),
                               sc.obstacles, np.zeros((0, 2)), np.zeros(0), [], {})
    assert c.clearance < 0.0 and c.thing == "obstacle[0]"


def test_the_arm_folded_into_its_own_platform_is_a_collision():
    sc = load_scenario(DEFAULT_SCENARIO)
    world = World.from_scenario(sc)
    assert world.arm_contact.clearance > 0.0 and not world.collision  # the home is clear of the body
    # Shoulder bent forward and down, the wrist turned back: the gripper ends inside the body
    # (0.24 m ahead of the platform origin, 0.33 m above the floor), well above the floor.
    world.arm = world.arm._replace(q=np.array([0.0, -2.0, 0.0, 1.0, 0.0, -1.5, 0.0]))
    tool = world.tool_pose()[:3, 3]
    assert tool[2] < robot.PLATFORM_BODY_HEIGHT - 0.2 and math.hypot(tool[0] - world.platform.x, tool[1] - world.platform.y) < 0.3
    events = step_still(world)
    assert (PLATFORM_BODY, "gripper") in [(e["with"], e["part"]) for e in events], events
