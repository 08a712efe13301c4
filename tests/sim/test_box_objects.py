"""Box objects (``shape = "box"``) and free objects pushed by the robot, in the simulator (issue 19)."""

import math

import numpy as np
import pytest

from services.perception.detect import detect_marker
from services.perception.ibvs import desired_features
from shared import robot
from shared.scenario import ScenarioError, parse_scenario
from sim import collisions
from sim import gripper as gripper_model
from sim.camera import render_camera
from sim.world import Commands, World
from tests.sim.scenario_helpers import base_dict, build

DT = 0.05
CARTON = {"name": "carton", "shape": "box", "position": [3.68, 3.0, 0.75], "size": [0.05, 0.06], "height": 0.12}


def with_carton(**changes) -> dict:
    data = base_dict()
    data["objects"] = [dict(CARTON, **changes)]
    data["tasks"] = [{"pick": "carton", "place": [7.0, 1.5, 0.40]}]
    return data


def test_a_box_object_loads_with_its_sides_and_a_cylinder_stays_the_default():
    sc = build(with_carton(yaw=0.3))
    carton = sc.object("carton")
    assert carton.shape == "box" and carton.size.tolist() == [0.05, 0.06] and carton.yaw == 0.3
    assert carton.radius == pytest.approx(0.025)  # half the narrower side: the width the fingers close on
    assert carton.footprint_radius == pytest.approx(math.hypot(0.05, 0.06) / 2)
    assert build(base_dict()).object("bottle").shape == "cylinder"


def test_the_marker_s_place_is_the_scenario_object_s():
    carton = build(with_carton(marker_height=0.05)).object("carton")
    assert carton.grasp_height == 0.05
    assert build(with_carton()).object("carton").grasp_height == robot.marker_height(0.12)  # the rule: 7.5 cm
    with pytest.raises(ScenarioError) as err:
        build(with_carton(marker_height=0.11))  # the 4 cm band would stick out over the 12 cm top
    assert err.value.field == "objects[0].marker_height"


@pytest.mark.parametrize("change, field", [
    ({"size": [0.08, 0.09]}, "objects[0].size"),  # both sides wider than the stroke: never graspable
    ({"size": [0.05, -0.01]}, "objects[0].size"),
    ({"radius": 0.03}, "objects[0].radius"),  # a box has sides, not a radius
    ({"shape": "sphere"}, "objects[0].shape"),
])
def test_a_bad_box_object_is_refused_with_its_field(change, field):
    with pytest.raises(ScenarioError) as err:
        build(with_carton(**change))
    assert err.value.field == field


def tool_at(centre, approach_yaw: float) -> np.ndarray:
    """Side-grasp tool pose (tool z along the approach, x down) with its centre at ``centre``."""
    z = np.array([math.cos(approach_yaw), math.sin(approach_yaw), 0.0])
    x = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, centre
    return T


def test_the_fingers_close_on_a_box_across_the_face_they_approach():
    box = gripper_model.Graspable(np.array([0.0, 0.0, 0.0]), 0.025, 0.12, np.array([0.05, 0.06]), 0.0)
    centre = [0.0, 0.0, 0.08]
    # Approaching along x the fingers close along y: the 6 cm side; along y: the 5 cm side.
    assert gripper_model.grip_width(tool_at(centre, 0.0), box) == pytest.approx(0.06)
    assert gripper_model.grip_width(tool_at(centre, math.pi / 2), box) == pytest.approx(0.05)
    # Across the diagonal a 5 x 6 cm box is 7.8 cm wide: more than the 6.8 cm stroke, not graspable.
    assert not gripper_model.between_fingers(tool_at(centre, math.radians(45)), box)
    state = gripper_model.initial_gripper()
    for _ in range(40):
        state, event = gripper_model.step_gripper(state, True, DT, tool_at(centre, 0.0), {"carton": box})
        if event == "grasp":
            break
    assert state.holding == "carton" and state.opening == pytest.approx(0.06)


@pytest.mark.parametrize("marker", [None, 0.05])
def test_a_box_object_is_drawn_with_its_green_band(marker):
    sc = build(with_carton() if marker is None else with_carton(marker_height=marker))
    carton = sc.object("carton")
    centre = carton.position + [0.0, 0.0, carton.grasp_height]
    T_tool = tool_at(centre - [0.0, robot.PREGRASP_STANDOFF, 0.0], math.pi / 2)
    seen = detect_marker(render_camera(sc, {}, T_tool @ robot.camera_in_tool()))
    want = desired_features(carton.radius, carton.height, shape="box")
    # The carton is approached along y (square to its 5 cm face: the fingers close across 5 cm).
    assert seen.visible and abs(seen.u - want.u) < 2.0 and abs(seen.v - want.v) < 2.0
    assert seen.area == pytest.approx(want.area, rel=0.05)  # the servo's depth from the area: within 2.5 %


def test_the_sphere_sample_pushes_a_box_out_of_its_deepest_penetration():
    obj = collisions.Cylinder("carton", np.array([1.0, 2.0, 0.75]), 0.025, 0.12, np.array([0.05, 0.06]), 0.0)
    # A 4 cm sphere centred 5 cm in front of the box's middle (its near face 2.5 cm in front): 1.5 cm deep.
    push = collisions.object_push(np.array([[0.95, 2.0, 0.81]]), np.array([0.04]), obj)
    assert push == pytest.approx([0.015, 0.0], abs=1e-9)
    assert collisions.object_push(np.array([[0.90, 2.0, 0.81]]), np.array([0.04]), obj) == pytest.approx([0.0, 0.0])


def test_an_arm_link_cutting_into_a_free_box_is_a_collision_and_shoves_it():
    _, points, radii, index = World.from_scenario(build(with_carton()))._arm_samples()
    k = int(np.nonzero(index == 4)[0][0])  # a sample on a link, far from the tool centre
    p, r = points[k], radii[k]
    # The box's near face (x - 2.5 cm) 1 cm inside that link's capsule, the box's middle at its
    # height, standing on a pedestal (a free object is pushed only where it stands on something).
    at = [float(p[0] + 0.025 + r - 0.01), float(p[1]), float(p[2] - 0.06)]
    data = with_carton(position=[at[0] + 1.0, at[1], 0.0])  # loaded clear of the arm, then put there
    data["obstacles"].append({"shape": "box", "center": [at[0] + 0.02, at[1]], "size": [0.06, 0.06], "height": at[2]})
    world = World.from_scenario(parse_scenario(data, "<test>"))  # the pedestal stands inside the footprint: not validated
    world.objects["carton"] = np.array(at)
    world.step(Commands(qd=np.zeros(7), wheels=(0.0, 0.0)), DT)
    events = [e for e in world.drain_events() if e["kind"] == "collision"]
    assert "object:carton" in [e["with"] for e in events], events
    assert world.pushed["carton"] >= 0.0095  # at least the 1 cm it was cut into
    moved = world.objects["carton"][:2] - at[:2]
    assert float(np.linalg.norm(moved)) == pytest.approx(world.pushed["carton"])
    assert moved[0] > 0.0  # away from the link


def test_a_free_object_in_the_air_is_not_pushed():
    world = World.from_scenario(build(with_carton()))
    _, points, radii, index = world._arm_samples()
    k = int(np.nonzero(index == 4)[0][0])
    at = np.array([points[k][0] + 0.025 + radii[k] - 0.01, points[k][1], points[k][2] - 0.06])
    world.objects["carton"] = at.copy()  # nothing under it: a scenario may start an object in the air
    world.step(Commands(qd=np.zeros(7), wheels=(0.0, 0.0)), DT)
    assert world.pushed["carton"] == 0.0 and np.array_equal(world.objects["carton"], at)
