"""Clearance geometry against hand-computed distances and a brute-force reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import robot
from shared.geometry import point_segment_distance
from shared.scenario import Obstacle
from sim import collisions
from sim.world import Commands, World
from tests.sim.scenario_helpers import base_dict, build

coord = st.floats(-3.0, 3.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=5), st.lists(st.tuples(coord, coord, coord, coord),
                                                                           min_size=1, max_size=4))
def test_segments_distance_matches_the_geometry_helper(points, segs):
    p = np.array(points)
    s = np.array(segs).reshape(-1, 2, 2)
    d = collisions.segments_distance(p, s)
    for i in range(len(p)):
        for j in range(len(s)):
            assert d[i, j] == pytest.approx(point_segment_distance(p[i], s[j, 0], s[j, 1])[0], abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(coord, coord, st.floats(0.1, 1.5), st.floats(0.1, 1.5), st.floats(-math.pi, math.pi))
def test_box_footprint_distance_matches_a_dense_boundary_sampling(px, py, sx, sy, yaw):
    box = Obstacle("box", np.array([0.3, -0.2]), 0.75, size=np.array([sx, sy]), yaw=yaw)
    p = np.array([[px, py]])
    d = collisions.footprint_distance(box, p)[0]
    corners = box.corners()
    edges = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    boundary = collisions.segments_distance(p, edges).min()
    assert abs(d) == pytest.approx(boundary, abs=1e-9)
    assert d == pytest.approx(box.footprint_distance(p[0]), abs=1e-12)


def test_prism_distance_above_beside_and_inside():
    # A table footprint 0.5 m away horizontally, point 0.2 m above its top: the corner distance.
    assert collisions.prism_distance(np.array([0.5]), np.array([0.95]), -math.inf, 0.75)[0] == pytest.approx(
        math.hypot(0.5, 0.2))
    assert collisions.prism_distance(np.array([-0.3]), np.array([0.80]), -math.inf, 0.75)[0] == pytest.approx(0.05)
    # Inside: 0.1 m under the top, 0.3 m from the side -> the shallowest way out, 0.1 m.
    assert collisions.prism_distance(np.array([-0.3]), np.array([0.65]), -math.inf, 0.75)[0] == pytest.approx(-0.1)
    # Below a hanging cylinder (an object held above): its bottom counts.
    assert collisions.prism_distance(np.array([-0.01]), np.array([0.4]), 0.5, 0.7)[0] == pytest.approx(0.1)


def test_arm_clearance_over_a_table_top_is_the_gap_minus_the_capsule_radius():
    # Put a low table right under the home tool point (tool pointing down), 0.1 m below the
    # tool centre point: the gripper capsule (r 0.045) ends at the TCP, so clearance = 0.055.
    data = base_dict()
    tcp = World.from_scenario(build(data)).tool_pose()[:3, 3]
    data["obstacles"].append({"shape": "box", "center": [float(tcp[0]), float(tcp[1])], "size": [0.16, 0.16],
                              "height": float(tcp[2] - 0.1)})
    w = World.from_scenario(build(data))
    assert w.arm_contact.thing == "obstacle[2]" and w.arm_contact.part == "gripper"
    assert w.arm_contact.clearance == pytest.approx(0.1 - 0.045, abs=1e-3)
    assert not w.collision


def test_the_platform_driving_into_a_mover_is_a_collision():
    # (A walking mover waits for the robot, sim.world.MOVER_YIELD_GAP: contact is the robot's doing.)
    data = base_dict()
    data["movers"] = [{"radius": 0.25, "speed": 0.0, "waypoints": [[2.0, 3.0]]}]
    w = World.from_scenario(build(data))
    w.safety_layer = False  # the collision model itself (the safety layer would stop short: test_safety.py)
    u = 0.3 / (math.pi * robot.WHEEL_DIAMETER)
    for _ in range(80):
        w.step(Commands(wheels=(u, u)), 0.05)
        if w.collision:
            break
    events = [e for e in w.drain_events() if e["kind"] == "collision"]
    assert events and events[0]["with"] == "mover[0]" and events[0]["part"] == "platform"
    # Contact when the centres are FOOTPRINT_RADIUS + 0.25 apart.
    assert w.platform.x == pytest.approx(2.0 - robot.FOOTPRINT_RADIUS - 0.25, abs=0.02)
