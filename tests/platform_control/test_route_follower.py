"""The route layer's decisions without a simulator: stuck -> recovery -> unreachable; no route."""

import math

import numpy as np

from services.platform_control.route import RouteFollower, RouteSettings
from shared.scenario import DEFAULT_SCENARIO, load_scenario

EMPTY_SCAN = {"ranges": np.full(181, 8.0), "angle_min": -math.pi / 2, "angle_increment": math.pi / 180,
              "range_max": 8.0}
DT = 0.05


def _hold(follower, t0, seconds, pose, target, yaw=lambda t: 0.0):
    guides = []
    for k in range(int(seconds / DT)):
        t = t0 + k * DT
        guides.append(follower.update(t, pose, target, EMPTY_SCAN, 1.0, yaw(t)))
    return guides, t0 + int(seconds / DT) * DT


def test_no_progress_triggers_recoveries_then_the_target_is_unreachable():
    s = RouteSettings()
    f = RouteFollower(load_scenario(DEFAULT_SCENARIO), s)
    target = (3.12, 3.0)
    t = 0.0
    for k in range(20):  # drive 0.5 m: the trail the back-off may use
        f.update(t, (1.0 + 0.025 * k, 3.0, 0.0), target, EMPTY_SCAN, 1.0, 0.0)
        t += DT
    guides, t = _hold(f, t, s.stuck_s + 1.0, (1.5, 3.0, 0.0), target)  # then nothing moves
    assert f.recoveries == 1 and f.marks
    backing = [g for g in guides if g is not None and g.motion is not None]
    assert backing and backing[0].motion[0] == -s.backoff_speed  # backs off along its track
    for _ in range(s.max_recoveries + 1):
        guides, t = _hold(f, t, s.stuck_s + 2.0 * s.backoff_m / s.backoff_speed + 1.0, (1.5, 3.0, 0.0), target)
        if f.status == "unreachable":
            break
    assert f.status == "unreachable" and "recoveries" in f.unreachable_reason
    assert f.recoveries_total == s.max_recoveries + 1
    assert guides[-1].stop and f.message()["status"] == "unreachable"


def test_heading_oscillation_is_stuck_before_the_no_progress_time():
    s = RouteSettings()
    f = RouteFollower(load_scenario(DEFAULT_SCENARIO), s)
    target = (3.12, 3.0)
    _hold(f, 0.0, 0.6 * s.stuck_s, (1.5, 3.0, 0.0), target, yaw=lambda t: 0.5 if int(t / 0.4) % 2 else -0.5)
    assert f.recoveries == 1


def test_a_target_the_map_cannot_reach_is_unreachable_at_once():
    f = RouteFollower(load_scenario(DEFAULT_SCENARIO))
    g = f.update(0.0, (1.0, 3.0, 0.0), (4.0, 3.0), EMPTY_SCAN, 1.0, 0.0)  # the middle of the table
    assert g.stop and f.status == "unreachable" and f.unreachable_reason == "no route over the map"


def test_a_free_straight_way_leaves_the_papers_target_direction():
    f = RouteFollower(load_scenario(DEFAULT_SCENARIO))
    g = f.update(0.0, (1.0, 3.0, 0.3), (3.12, 3.0), EMPTY_SCAN, 1.0, 0.0)
    assert g.psi_tar == 0.0 and g.d_tar == 3.12 - 1.0 and g.motion is None and not g.stop


def test_a_recovery_backs_off_to_where_the_arm_can_turn_clear():
    from services.platform_control import route as route_mod

    f = RouteFollower(load_scenario(DEFAULT_SCENARIO), RouteSettings())
    need = f.arm_sweep + route_mod.ARM_SWEEP_MARGIN
    assert 0.55 < f.arm_sweep < 0.65  # the wrist and gripper at home stand 0.5 m out, beyond the 0.40 m footprint
    # came in at 30 deg toward the wall y = 0, now 0.45 m from it: 0.3 m back the arm would still
    # reach within its sweep of the wall; the recovery backs off farther, along the way it came
    end = np.array([2.0, 0.45])
    way = np.array([-math.cos(math.radians(30)), math.sin(math.radians(30))])
    f._trail = [tuple(end + s * way) for s in np.arange(1.5, -0.001, -0.02)]
    p = f._backoff_point(end)
    assert p is not None and f._clearance(p) >= need and np.linalg.norm(p - end) > 0.35
    assert np.linalg.norm(p - end) <= RouteSettings().backoff_max_m
    # along the wall at 0.45 m there is no such point within reach: the old 0.3 m back-off
    f._trail = [(2.0 - s, 0.45) for s in np.arange(1.5, -0.001, -0.02)]
    p = f._backoff_point(np.array([2.0, 0.45]))
    assert p is not None and abs(np.linalg.norm(p - [2.0, 0.45]) - 0.3) < 0.03
