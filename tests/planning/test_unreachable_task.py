"""A platform target the route layer reports unreachable ends the task with reason `unreachable`."""

import numpy as np

from services.coordinator.mission import Mission, Observation
from services.coordinator.service import _unreachable_target
from shared import robot
from shared.scenario import DEFAULT_SCENARIO, load_scenario


def _obs(t, unreachable=None):
    return Observation(t, np.array([1.0, 3.0, 0.0]), np.eye(4), robot.GRIPPER_MAX_OPENING, None, False, False, 0.0,
                       unreachable)


def test_an_unreachable_stand_point_fails_the_task_instead_of_running_to_max_time():
    mis = Mission(load_scenario(DEFAULT_SCENARIO))
    plan = mis.update(_obs(0.0))
    assert plan.phase == "approach"
    stand = plan.platform_target
    assert mis.update(_obs(0.05, unreachable=stand + np.array([1.0, 0.0]))).phase == "approach"  # another target
    plan = mis.update(_obs(0.10, unreachable=stand))
    assert plan.phase == "done" and mis.records[0].failed == "unreachable"


def test_only_an_unreachable_route_message_names_a_target():
    msg = {"status": "unreachable", "target": [3.1, 3.0]}
    assert np.allclose(_unreachable_target(msg), [3.1, 3.0])
    assert _unreachable_target({"status": "following", "target": [3.1, 3.0]}) is None
    assert _unreachable_target(None) is None
