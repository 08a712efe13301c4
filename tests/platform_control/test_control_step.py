"""control_step without a network: safety gate, ramps, limits, Eq. 1 scaling."""

import math

import numpy as np
import pytest

from services.platform_control.step import ControlSettings, TickInputs, control_step, initial_state, travel_to_contact
from shared import robot
from shared.dynamics import arrival, body_velocity

S = ControlSettings()
DT = 0.05


def scan(n=181, fill=8.0):
    return {"ranges": np.full(n, fill), "angle_min": -math.pi / 2, "angle_increment": math.pi / (n - 1),
            "range_max": 8.0}


def inputs(target=(6.0, 0.0), w_mobile=1.0, pose=(0.0, 0.0, 0.0), stop=False, stale=(), ranges=None):
    sc = scan()
    if ranges is not None:
        sc["ranges"] = ranges
    plan = {"phase": "move", "platform_target": None if target is None else np.array(target, float),
            "visual_servo": False, "stop": stop}
    return TickInputs({"x": pose[0], "y": pose[1], "theta": pose[2]}, sc, plan, {"w_mobile": w_mobile}, stale)


def drive(state, inp, n):
    out = []
    for _ in range(n):
        r = control_step(state, inp, DT, S, np.random.default_rng(0))
        state = r.state
        out.append(r)
    return state, out


def motion(r):
    return body_velocity(r.wheels["u_left"], r.wheels["u_right"])  # (yaw rate, v)


def test_accelerates_within_limits_to_full_speed():
    state, out = drive(initial_state(), inputs(), 200)
    v = np.array([motion(r)[1] for r in out])
    assert np.all(np.diff(v) <= robot.A_MAX * DT + 1e-9)
    assert v.max() <= robot.V_MAX + 1e-9
    assert v[-1] == pytest.approx(robot.V_MAX, abs=0.02)
    assert all(r.mode == "run" for r in out)


def test_turns_towards_the_target_within_yaw_limits():
    state, out = drive(initial_state(), inputs(target=(0.0, 5.0)), 40)
    yaw = np.array([motion(r)[0] for r in out])
    assert yaw[-1] > 0.5  # target on the left: turn left
    assert np.abs(yaw).max() <= robot.YAW_RATE_MAX + 1e-9
    assert np.all(np.abs(np.diff(yaw)) <= robot.YAW_ACC_MAX * DT + 1e-9)


@pytest.mark.parametrize("w", [0.0, 0.3, 1.0])
def test_eq1_scales_the_motion_by_w_mobile(w):
    _, out = drive(initial_state(), inputs(w_mobile=w), 200)
    assert motion(out[-1])[1] == pytest.approx(w * robot.V_MAX, abs=0.02)


@pytest.mark.parametrize("kind", ["stale", "nan_pose", "nan_scan", "nan_target", "stop", "no_target"])
def test_bad_or_stale_input_ramps_to_a_stop_and_never_jumps(kind):
    state, before = drive(initial_state(), inputs(target=(50.0, 0.0)), 200)  # at full speed
    v_before = motion(before[-1])[1]
    assert v_before == pytest.approx(robot.V_MAX, abs=1e-3)
    bad = {
        "stale": inputs(stale=("state/pose",)),
        "nan_pose": inputs(pose=(float("nan"), 0.0, 0.0)),
        "nan_scan": inputs(ranges=np.r_[np.full(180, 8.0), np.nan]),
        "nan_target": inputs(target=(float("nan"), 1.0)),
        "stop": inputs(stop=True),
        "no_target": inputs(target=None),
    }[kind]
    state, out = drive(state, bad, 60)
    v = np.array([motion(r)[1] for r in out])
    assert v[0] == pytest.approx(v_before - robot.A_MAX * DT, abs=1e-9)  # ramped, not cut
    assert np.all(np.diff(v) >= -robot.A_MAX * DT - 1e-9) and np.all(np.diff(v) <= 1e-12)
    assert v[-1] == 0.0
    assert out[-1].mode == {"nan_pose": "nan", "nan_scan": "nan", "nan_target": "nan"}.get(kind, kind)


def test_missing_message_counts_as_stale():
    inp = inputs()._replace(weights=None)
    r = control_step(initial_state(), inp, DT, S)
    assert r.mode == "stale" and r.wheels == {"u_left": 0.0, "u_right": 0.0}


def test_motion_resumes_only_when_every_input_is_fresh():
    state, _ = drive(initial_state(), inputs(), 100)
    state, _ = drive(state, inputs(stale=("coord/weights",)), 60)
    r = control_step(state, inputs(stale=("sensor/scan",)), DT, S)
    assert motion(r)[1] == 0.0
    state, out = drive(r.state, inputs(), 10)
    v = [motion(x)[1] for x in out]
    assert v[0] > 0 and v[0] <= robot.A_MAX * DT + 1e-9 and v[-1] > v[0]


def test_braking_guard_keeps_the_stopping_distance():
    # a wall 0.5 m in front of the footprint: speed must stay <= sqrt(2 a (d - margin))
    n = 181
    ranges = np.full(n, 8.0)
    ranges[80:101] = 0.5 + robot.FOOTPRINT_RADIUS - robot.LASER_MOUNT[0]
    state, out = drive(initial_state(), inputs(ranges=ranges), 100)
    for r in out:
        assert motion(r)[1] <= math.sqrt(2 * robot.A_MAX * (0.5 - S.stop_margin)) + 1e-9


def _travel(d, bearing, g):
    """travel_to_contact for points given as clearance d from the footprint and bearing."""
    r = robot.FOOTPRINT_RADIUS + np.asarray(d, dtype=float)
    return travel_to_contact(r * np.cos(bearing), r * np.sin(bearing), g)


def test_travel_to_contact_by_hand():
    R = robot.FOOTPRINT_RADIUS
    g = R + 0.05
    # straight ahead at clearance 0.5: contact after 0.5 - 0.05 m
    assert _travel(np.array([0.5]), np.array([0.0]), g) == pytest.approx(0.45)
    # a point at centre distance r, bearing b: by the circle-line formula
    r, b = 1.0, math.radians(20.0)
    expected = r * math.cos(b) - math.sqrt(g ** 2 - (r * math.sin(b)) ** 2)
    assert _travel(np.array([r - R]), np.array([b]), g) == pytest.approx(expected)
    # beside the swept band, behind, or nothing: free
    assert _travel(np.array([0.1]), np.array([math.radians(80.0)]), g) == math.inf  # r sin b = 0.49 > g
    assert _travel(np.array([0.01]), np.array([math.radians(120.0)]), g) == math.inf
    assert _travel(np.zeros(0), np.zeros(0), g) == math.inf
    # already within the margin and ahead: stop
    assert _travel(np.array([0.02]), np.array([math.radians(70.0)]), g) == 0.0


def _ranges_with_point(fx, fy, n=181):
    """A scan (platform at the origin, heading 0) with its nearest return at platform-frame (fx, fy); the
    next beam sees the same thing 1 cm farther (a single-beam return is a speckle, obstacles.despeckle)."""
    ranges = np.full(n, 8.0)
    lx, ly = fx - robot.LASER_MOUNT[0], fy - robot.LASER_MOUNT[1]
    k = int(round((math.atan2(ly, lx) + math.pi / 2) / (math.pi / (n - 1))))
    ranges[k] = math.hypot(lx, ly)
    ranges[k + 1] = ranges[k] + 0.01
    return ranges, (math.pi / (n - 1)) * k - math.pi / 2


def test_the_guard_remembers_a_point_beside_the_footprint_that_left_the_view():
    # A person 0.42 m to the right, seen ahead of the laser; the platform then moves 0.15 m on:
    # the person is beside the front half of the footprint, out of the laser's 180 degrees, and
    # still in the way of the swept footprint. The guard must keep braking for it.
    ranges, angle = _ranges_with_point(0.37, -0.42)
    lx = robot.LASER_MOUNT[0] + ranges[ranges < 8.0][0] * math.cos(angle)
    ly = ranges[ranges < 8.0][0] * math.sin(angle)
    r1 = control_step(initial_state(), inputs(ranges=ranges), DT, S)
    assert r1.telemetry["n_blind"] == 0  # in view: the scan itself says it is there
    empty = np.full(181, 8.0)
    r2 = control_step(r1.state, inputs(ranges=empty, pose=(0.15, 0.0, 0.0)), DT, S)
    assert r2.telemetry["n_blind"] == 1
    fx, fy = lx - 0.15, ly
    g = robot.FOOTPRINT_RADIUS + S.stop_margin
    travel = fx - math.sqrt(g ** 2 - fy ** 2)
    assert r2.telemetry["v_safe"] == pytest.approx(math.sqrt(2 * robot.A_MAX * travel), rel=1e-6)
    # forgotten after blind_memory_s: unbounded again (telemetry -1)
    state = r2.state
    for _ in range(int(S.blind_memory_s / DT) + 2):
        r = control_step(state, inputs(ranges=empty, pose=(0.15, 0.0, 0.0)), DT, S)
        state = r.state
    assert r.telemetry["n_blind"] == 0 and r.telemetry["v_safe"] == -1.0


def test_telemetry_has_the_documented_fields_and_is_finite():
    _, out = drive(initial_state(), inputs(), 3)
    t = out[-1].telemetry
    for key in ("w_tar", "w_obs", "alpha_tar", "alpha_obs", "gamma_tar_obs", "gamma_obs_tar", "rho", "phi",
                "phi_dot", "v"):
        assert math.isfinite(t[key])


def test_bad_dt_stops():
    r = control_step(initial_state(), inputs(), float("nan"), S)
    assert r.mode == "error" and r.wheels == {"u_left": 0.0, "u_right": 0.0}


def test_a_scan_without_beams_stops():
    r = control_step(initial_state(), inputs(ranges=np.empty(0)), DT, S)
    assert r.mode == "invalid" and r.wheels == {"u_left": 0.0, "u_right": 0.0}


def test_a_single_beam_speckle_is_no_obstacle_but_two_beams_are():
    from services.platform_control.obstacles import despeckle

    ranges = np.full(181, 5.0)
    ranges[40] = 0.8  # dust, a reflection: one beam
    ranges[100:102] = 1.0  # something two beams wide
    ranges[120:] = 2.0  # a depth edge 5 m -> 2 m, with a mixed pixel between the surfaces at beam 119
    ranges[119] = 3.4
    out = despeckle(ranges, 8.0)
    assert out[40] == 8.0 and out[119] == 8.0
    assert np.all(np.delete(out, [40, 119]) == np.delete(ranges, [40, 119]))


def test_at_its_stand_point_the_platform_turns_in_place_to_face_the_object():
    """shared/dynamics/arrival.py: within 0.1 m of its target with plan.platform_heading, Eq. 13 alone
    turns the base on the spot (no speed), here from facing +x to facing -y, behind it on the right.
    A wall 0.3 m ahead does not push it (the obstacle term is off while turning in place)."""
    ranges = np.full(181, 8.0)
    ranges[80:101] = 0.3  # something right in front
    goal = -math.pi / 2 - 0.3
    state, theta, out = initial_state(), 0.0, []
    for _ in range(200):  # the base turns as commanded (the pose follows the command)
        inp = inputs(target=(0.05, 0.0), ranges=ranges, pose=(0.0, 0.0, theta))
        inp.plan["platform_heading"] = goal
        r = control_step(state, inp, DT, S, np.random.default_rng(0))
        state, theta = r.state, theta + motion(r)[0] * DT
        out.append(r)
    turning = [r for r in out if r.telemetry["turning"]]
    assert out[0].telemetry["turning"] and len(turning) >= 20 and not out[-1].telemetry["turning"]
    assert max(abs(motion(r)[1]) for r in turning) < 1e-9  # never a forward or backward metre while turning
    # the shorter way round, to within half the tolerance, and no overshoot past it
    assert theta == pytest.approx(goal, abs=arrival.HEADING_TOL / 2 + 0.01)
    assert min(math.degrees(theta) for theta in np.cumsum([motion(r)[0] * DT for r in out])) > math.degrees(goal) - 2
    assert abs(motion(out[-1])[0]) < 0.02  # and it stops turning there


def test_far_from_its_target_the_heading_changes_nothing():
    plain = drive(initial_state(), inputs(target=(3.0, 1.0)), 40)[1]
    inp = inputs(target=(3.0, 1.0))
    inp.plan["platform_heading"] = 2.0
    with_heading = drive(initial_state(), inp, 40)[1]
    assert [r.wheels for r in plain] == [r.wheels for r in with_heading]
    assert not any(r.telemetry["turning"] for r in with_heading)
