"""Task sequencing and grasp geometry of the coordinator (pure, no network)."""

import numpy as np
import pytest

from services.coordinator import grasping
from services.coordinator import mission as m
from services.coordinator.mission import Mission, Observation
from shared import robot
from shared.scenario import DEFAULT_SCENARIO, load_scenario


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DEFAULT_SCENARIO)


def obs(t, tool, holding=None, opening=robot.GRIPPER_MAX_OPENING, visible=False, aligned=False, w_acq=1.0, pose=(3.0, 3.0, 0.0)):
    return Observation(t, np.array(pose), tool, opening, holding, visible, aligned, w_acq)


def test_stand_point_is_clear_and_at_the_reach_distance(scenario):
    obj = scenario.objects[0]
    p = grasping.stand_point(scenario, obj.position[:2], scenario.robot.start[:2])
    assert grasping.clearance(scenario, p) >= grasping.STAND_CLEARANCE
    assert np.linalg.norm(p - obj.position[:2]) == pytest.approx(grasping.STAND_DISTANCE, abs=0.05)
    # the robot starts left of the table: it stands on the left side
    assert p[0] < obj.position[0]


def test_stand_point_for_the_place_box_moves_out_to_a_clear_ring(scenario):
    place = scenario.tasks[0].place
    p = grasping.stand_point(scenario, place[:2], (5.0, 2.0))
    assert grasping.clearance(scenario, p) >= grasping.STAND_CLEARANCE
    assert np.linalg.norm(p - place[:2]) <= grasping.STAND_DISTANCE_MAX + 1e-9


def test_grasp_frame_approaches_horizontally_with_horizontal_fingers():
    T = grasping.grasp_pose([3.7, 3.0, 0.875], [3.08, 3.0])
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(T[:3, 2], [1.0, 0.0, 0.0])  # approach towards the object
    assert abs(T[2, 1]) < 1e-12  # fingers (tool y) close horizontally
    pre = grasping.pregrasp_pose(T)
    assert np.allclose(pre[:3, 3], [3.7 - robot.PREGRASP_STANDOFF, 3.0, 0.875])


def test_place_pose_holds_the_object_just_above_the_place(scenario):
    T = grasping.place_pose([7.0, 1.5, 0.40], 0.125, [6.3, 1.5])
    assert T[2, 3] == pytest.approx(0.40 + 0.125 + grasping.PLACE_DROP)
    assert grasping.place_pose([7.0, 1.5, 0.40], 0.125, [6.3, 1.5], 0.05)[2, 3] == pytest.approx(0.40 + 0.125 + 0.05)


def run_to(mis, phase, t, tool, **kw):
    plan = mis.update(obs(t, tool, **kw))
    assert plan.phase == phase, (plan.phase, phase)
    return plan


def test_a_whole_task_goes_through_every_phase(scenario):
    mis = Mission(scenario)
    far = np.eye(4)
    plan = run_to(mis, "approach", 0.0, far)
    assert plan.target_present and plan.platform_target is not None and not plan.visual_servo
    pre = plan.tool_target
    plan = run_to(mis, "servo", 1.0, pre, visible=True)
    assert plan.visual_servo
    run_to(mis, "servo", 1.1, pre, visible=True, aligned=True)
    plan = run_to(mis, "reach", 1.7, pre, visible=True, aligned=True)
    reach = plan.tool_target
    assert np.linalg.norm(reach[:3, 3] - pre[:3, 3]) == pytest.approx(robot.PREGRASP_STANDOFF)
    plan = run_to(mis, "close", 2.0, reach)
    assert plan.gripper_close
    plan = run_to(mis, "lift", 2.5, reach, holding="bottle", opening=0.06)
    assert mis.records[0].picked and mis.records[0].t_picked_s == 2.5
    lifted = plan.tool_target
    plan = run_to(mis, "lift", 3.0, lifted, holding="bottle")  # lifted: now drawn back beyond the edge
    back = plan.tool_target
    assert back[2, 3] == pytest.approx(lifted[2, 3]) and np.dot(back[:2, 3] - lifted[:2, 3], lifted[:2, 2]) < -0.05
    plan = run_to(mis, "transport", 3.2, back, holding="bottle")
    place_stand, place = plan.platform_target, plan.tool_target
    assert place_stand[0] > 5.0 and plan.gripper_close
    run_to(mis, "transport", 4.0, np.eye(4), holding="bottle")
    plan = run_to(mis, "lower", 5.0, place, holding="bottle")
    set_down = plan.tool_target
    assert plan.gripper_close and set_down[2, 3] == pytest.approx(place[2, 3] - grasping.PLACE_HOVER + grasping.PLACE_SET_DOWN)
    assert np.allclose(set_down[:2, 3], place[:2, 3])  # straight down
    plan = run_to(mis, "release", 5.5, set_down, holding="bottle")
    assert not plan.gripper_close
    plan = run_to(mis, "withdraw", 6.0, set_down, holding=None, opening=robot.GRIPPER_MAX_OPENING)
    assert plan.tool_target[2, 3] == pytest.approx(set_down[2, 3] + grasping.WITHDRAW_RISE)  # backs off rising
    assert mis.records[0].placed
    plan = run_to(mis, "done", 10.5, set_down)
    assert not plan.target_present and mis.finished


def test_marker_never_seen_is_retried_then_the_task_fails(scenario):
    mis = Mission(scenario)
    pre = mis.update(obs(0.0, np.eye(4))).tool_target
    t = 1.0
    for attempt in range(m.MAX_RETRIES + 1):
        mis.update(obs(t, pre))
        t += m.MARKER_UNSEEN_S + 0.1
        plan = mis.update(obs(t, pre))
        pre = plan.tool_target if plan.tool_target is not None else pre
        t += 0.1
    assert mis.finished
    assert mis.records[0].failed == "marker never seen" and mis.records[0].retries == m.MAX_RETRIES + 1


def grasped_and_closing(mis):
    """Drive a new mission through approach, servo and reach; returns the reach target (phase close at t = 2.0)."""
    pre = mis.update(obs(0.0, np.eye(4))).tool_target
    mis.update(obs(1.0, pre, visible=True))
    mis.update(obs(1.1, pre, visible=True, aligned=True))
    reach = mis.update(obs(1.7, pre, visible=True, aligned=True)).tool_target
    mis.update(obs(2.0, reach))
    return reach


def in_transport(mis):
    """Drive a new mission up to transport with the bottle held (lifted, then drawn back beyond the
    edge); returns (lift target, place target) at t = 2.2."""
    reach = grasped_and_closing(mis)
    lift = mis.update(obs(2.1, reach, holding="bottle")).tool_target
    back = mis.update(obs(2.15, lift, holding="bottle")).tool_target
    place = mis.update(obs(2.2, back, holding="bottle")).tool_target
    return lift, place


def test_a_grasp_that_does_not_hold_is_retried(scenario):
    mis = Mission(scenario)
    reach = grasped_and_closing(mis)
    assert mis.phase == "close"
    plan = mis.update(obs(2.0 + m.CLOSE_TIMEOUT_S + 0.1, reach, holding=None, opening=0.0))
    assert plan.phase == "approach" and not plan.gripper_close and mis.records[0].retries == 1


def test_the_arm_must_be_acquiring_before_the_servo_starts(scenario):
    mis = Mission(scenario)
    pre = mis.update(obs(0.0, np.eye(4))).tool_target
    assert mis.update(obs(1.0, pre, visible=True, w_acq=0.2)).phase == "approach"


def test_dropping_the_object_in_transport_fails_the_task(scenario):
    mis = Mission(scenario)
    lift, _ = in_transport(mis)
    assert mis.phase == "transport"
    mis.update(obs(3.0, lift, holding=None))
    assert mis.finished and mis.records[0].failed == "object dropped during transport"


def test_release_when_the_arm_settles_just_outside_the_tight_tolerance(scenario):
    mis = Mission(scenario)
    _, place = in_transport(mis)
    near = place.copy()
    near[2, 3] += 0.025  # 2.5 cm above: outside PLACE_TOL, inside PLACE_SETTLED_TOL
    t = 3.0
    while t < 3.0 + m.SETTLED_S - 0.1:
        assert mis.update(obs(t, near, holding="bottle")).phase == "transport"
        t += 0.05
    t += 0.3
    assert mis.update(obs(t, near, holding="bottle")).phase == "lower"


def lowering(mis, place, t0=3.0):
    """Hold the tool at the place with the base standing until the lower starts: (its set-down pose, the time)."""
    t = t0
    while mis.phase == "transport":
        t += 0.05
        plan = mis.update(obs(t, place, holding="bottle"))
        assert t < t0 + 2 * m.BASE_STILL_S + 0.2
    assert mis.phase == "lower"
    return plan.tool_target, t


def test_the_set_down_waits_for_the_base_to_stand(scenario):
    mis = Mission(scenario)
    _, place = in_transport(mis)
    t = 3.0
    for i in range(40):  # the tool held at the hover pose while the base creeps 2 cm/s
        t += 0.05
        assert mis.update(obs(t, place, holding="bottle", pose=(3.0 + 0.001 * i, 3.0, 0.0))).phase == "transport"
    for _ in range(int(m.BASE_STILL_S / 0.05) + 2):  # then stands
        t += 0.05
        plan = mis.update(obs(t, place, holding="bottle", pose=(3.04, 3.0, 0.0)))
    assert plan.phase == "lower"


def test_lowering_stops_where_the_object_stops_descending(scenario):
    # contact: the tool stays 2 cm over the set-down height and no longer moves -> release there
    mis = Mission(scenario)
    _, place = in_transport(mis)
    set_down, t = lowering(mis, place)
    blocked = set_down.copy()
    blocked[2, 3] += 0.02
    t0 = t
    while mis.phase == "lower":
        t += 0.05
        mis.update(obs(t, blocked, holding="bottle"))
        assert t < t0 + m.SETTLED_S + 0.5
    assert mis.phase == "release" and "stopped descending" in mis.transitions[-1].reason


def test_an_object_held_too_high_over_the_surface_is_not_dropped(scenario):
    """The arm cannot get down to the set-down height (it stops 3.5 cm over it, or times out 9 cm over
    it): the gripper stays closed and the place is tried from another stand point; out of tries,
    the place fails as blocked. Never a release from height (campaign household-s1-0007)."""
    mis = Mission(scenario)
    _, place = in_transport(mis)
    set_down, t = lowering(mis, place)
    high = set_down.copy()
    high[2, 3] += 0.035  # inside the settle tolerance, above RELEASE_HEIGHT_MAX
    t0 = t
    while mis.phase == "lower":
        t += 0.05
        plan = mis.update(obs(t, high, holding="bottle"))
        assert t < t0 + m.SETTLED_S + 0.5
    assert mis.phase == "transport" and plan.gripper_close, mis.transitions[-1]
    assert "set-down height not reached" in mis.transitions[-1].reason and mis.records[0].place_attempts == 2
    # the lower time-out, 9 cm over the set-down height and still creeping down, on every try left
    while mis.phase == "transport":
        set_down, t = lowering(mis, plan.tool_target, t)
        t0 = t
        while mis.phase == "lower":
            t += 0.05
            creeping = set_down.copy()
            creeping[2, 3] += 0.09 - 0.001 * (t - t0)  # 1 mm/s: never settled, never down
            plan = mis.update(obs(t, creeping, holding="bottle"))
            assert t < t0 + m.LOWER_TIMEOUT_S + 0.5
    assert mis.records[0].failure == m.PLACE_BLOCKED and not mis.records[0].placed
    assert mis.records[0].place_attempts == mis.max_retries + 1
    assert not any(tr.new == "release" for tr in mis.transitions), mis.transitions


def test_stand_points_prefer_open_floor(scenario):
    place = scenario.tasks[0].place
    p = grasping.stand_point(scenario, place[:2], (2.8, 3.0))
    # the pillar beside the box is avoided: open floor around the stand point
    assert grasping.clearance(scenario, p, ignore_around=place[:2]) >= 0.9


def test_an_approach_that_makes_no_progress_is_retried_from_another_stand_point(scenario):
    mis = Mission(scenario)
    far = np.eye(4)
    plan = mis.update(obs(0.0, far))
    first = plan.platform_target.copy()
    t = 0.0
    while mis.records[0].retries == 0:  # the platform never moves, the tool never comes
        t += 0.5
        plan = mis.update(obs(t, far))
        assert t <= m.STALL_S + 1.0
    assert plan.phase == "approach" and mis.records[0].attempts == 2
    assert np.linalg.norm(plan.platform_target - first) >= grasping.AVOID_SEPARATION
    assert "no progress" in mis.transitions[-1].reason
    while not mis.finished:  # every retry stalls too: the task fails with a code, not at max_time
        t += 0.5
        mis.update(obs(t, far))
    rec = mis.records[0]
    assert rec.failure == m.APPROACH_STALLED and rec.attempts == m.MAX_RETRIES + 1
    assert t <= (m.MAX_RETRIES + 1) * (m.STALL_S + 1.0)


def test_a_place_that_is_never_reached_is_retried_then_fails_as_place_blocked(scenario):
    mis = Mission(scenario)
    _, place = in_transport(mis)
    stands = [mis.plan().platform_target.copy()]
    t, stuck = 2.2, np.eye(4)  # the object stays held far from its place
    while not mis.finished:
        t += 0.5
        plan = mis.update(obs(t, stuck, holding="bottle"))
        if plan.phase == "transport" and all(np.linalg.norm(plan.platform_target - s) > 1e-9 for s in stands):
            stands.append(plan.platform_target.copy())
        assert t < 200.0
    rec = mis.records[0]
    assert rec.failure == m.PLACE_BLOCKED and rec.place_attempts == m.MAX_RETRIES + 1 and len(stands) == 3
    assert not mis.plan().gripper_close


def test_an_object_no_free_stand_point_can_reach_fails_at_once():
    from shared.scenario import load_scenario as load
    from tests.conftest import ROOT

    sc = load(ROOT / "tests" / "mission" / "scenarios" / "unreachable.toml")
    mis = Mission(sc)
    plan = mis.update(obs(0.0, np.eye(4), pose=tuple(sc.robot.start)))
    assert plan.phase == "done" and mis.records[0].failure == m.UNREACHABLE and mis.records[0].attempts == 0
    assert [tr.new for tr in mis.transitions] == ["done"] and "unreachable_stand_point" in mis.transitions[-1].reason


def test_every_phase_change_has_a_reason(scenario):
    mis = Mission(scenario)
    in_transport(mis)
    assert [tr.new for tr in mis.transitions] == ["approach", "servo", "reach", "close", "lift", "lift", "transport"]
    assert all(tr.reason for tr in mis.transitions)


def test_the_lift_draws_the_object_back_beyond_its_surface_edge():
    # The 30 cm bottle 15 cm in on the 1.0 m shelf: lifted 6 cm and drawn back until it and the
    # gripper around it are 2 cm beyond the shelf's edge, so the joint-space retract that follows cannot sweep it
    # through the shelf (it did, 6 cm deep, before; docs/coordinator.md).
    from tests.conftest import ROOT

    sc = load_scenario(ROOT / "tests" / "mission" / "scenarios" / "tall-deep-shelf.toml")
    bottle, shelf = sc.object("bottle"), sc.obstacles[0]
    stand = grasping.stand_point(sc, bottle.position[:2], sc.robot.start[:2])
    grasp = grasping.grasp_pose(bottle.position + [0.0, 0.0, 0.15], stand)
    lift = grasping.lift_pose(grasp, sc, bottle.position, bottle.radius)
    assert lift[2, 3] == pytest.approx(grasp[2, 3] + grasping.LIFT_HEIGHT)
    base_after = bottle.position[:2] + (lift[:2, 3] - grasp[:2, 3])
    assert shelf.footprint_distance(base_after) >= grasping.GRIPPER_RADIUS + grasping.LIFT_BACKOFF_MARGIN
    assert np.linalg.norm(lift[:2, 3] - grasp[:2, 3]) <= grasping.LIFT_BACKOFF_MAX + 1e-9


def test_progress_along_a_route_that_leads_away_first_is_not_a_stall(scenario):
    # The straight distance to the place stand point does not shrink for 30 s (the route goes round
    # the table first) while the route's length left does: no retry. The same 30 s with the route
    # standing still is a stall.
    for moving, expect_retry in ((True, False), (False, True)):
        mis = Mission(scenario)
        in_transport(mis)
        stand = mis.plan().platform_target.copy()
        far = stand + np.array([-2.0, 0.0])
        t, left = 2.2, 6.0
        while t < 32.2:
            t += 0.5
            if moving:
                left -= 0.05
            mis.update(obs(t, np.eye(4), holding="bottle", pose=(far[0], far[1], 0.0))._replace(route_left=(stand, left)))
        assert (mis.records[0].place_attempts > 1) is expect_retry, mis.transitions[-1]


def test_the_route_left_is_measured_from_the_pose_along_the_waypoints_ahead():
    from services.coordinator.service import _route_left

    route = {"status": "following", "waypoints": [0.0, 0.0, 1.0, 0.0, 1.0, 2.0, 3.0, 2.0], "next": 2, "target": [3.0, 2.0]}
    target, left = _route_left(route, np.array([1.0, 1.0, 0.0]))
    assert np.allclose(target, [3.0, 2.0]) and left == pytest.approx(1.0 + 2.0)
    assert _route_left({**route, "status": "unreachable"}, np.zeros(3)) is None
    assert _route_left({**route, "waypoints": [], "next": -1}, np.zeros(3)) is None
    assert _route_left(None, np.zeros(3)) is None


def test_an_object_too_short_for_a_side_grasp_fails_at_once_as_no_grasp(scenario):
    import dataclasses

    cube = dataclasses.replace(scenario.objects[0], height=0.05)  # grasped 3 cm up: the wrist in the table
    mis = Mission(dataclasses.replace(scenario, objects=(cube, *scenario.objects[1:])))
    plan = mis.update(obs(0.0, np.eye(4), pose=tuple(scenario.robot.start)))
    rec = mis.records[0]
    assert plan.phase == "done" and rec.failure == m.NO_GRASP and rec.attempts == 0, mis.transitions
    assert "top grasps are not implemented" in rec.failed
    tall = dataclasses.replace(scenario.objects[0], height=0.08)  # 6 cm up: the lowest side grasp
    assert Mission(dataclasses.replace(scenario, objects=(tall, *scenario.objects[1:]))).update(
        obs(0.0, np.eye(4), pose=tuple(scenario.robot.start))).phase == "approach"


def test_the_servo_waits_until_the_platform_has_arrived(scenario):
    """The tool at the pre-grasp while Mobile is still on (the base turning to face the object):
    the servo starts only once Mobile is off (docs/platform_control.md, "Arrival")."""
    mis = Mission(scenario)
    pre = mis.update(obs(0.0, np.eye(4))).tool_target
    moving = obs(1.0, pre, visible=True)._replace(w_mobile=0.9)
    assert mis.update(moving).phase == "approach"
    assert mis.update(moving._replace(t=1.05, w_mobile=0.2)).phase == "servo"
