"""Issue 19: grasp and place what a person would ask for, as whole missions through `mobman run`.

Each scenario in tests/mission/scenarios/ covers several of the issue's cases (docs/coordinator.md
"Grasp cases" has the figures):

* household-table: a 14 cm box (a 5.5 cm square carton, shape "box") 15 cm in from the edge of a
  0.72 m table between a 12 cm can and a 10 cm cup (12 cm in, 15 cm either side), picked first
  with both neighbours beside it, then the can and the cup, all onto a 0.40 m box: two objects
  (three) on one table in the harder order, short objects, a box, an object 15 cm in;
* tall-deep-shelf: a 30 cm bottle 15 cm in on a 1.0 m shelf, onto a 0.30 m stool;
* unreachable: a can in the middle of a 2.4 m table, out of reach from every free floor point.

Measured (docs/coordinator.md, "Grasp cases"): household-table places 0.2 / 0.4 / 0.1 cm, nothing
pushed; tall-deep-shelf 1.2 cm (3.0 cm with the realistic map: its pose error at the release is
2.8 cm). short-pair.toml (the cup and the can onto a 0.40 m box) is a subset of household-table
and not run here. Not covered: a 5 cm cube (it needs a top grasp: not implemented).
"""

from __future__ import annotations

import pytest

from tests.mission.test_mission_runs import metrics_of, mobman_run

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CASES = __import__("pathlib").Path(__file__).parent / "scenarios"
PLACE_ERROR_MAX = 0.02  # m, the bound (the success tolerance is 5 cm)
DISTURBED_MAX = 0.01  # m, how far the robot may move an object it is not carrying


@pytest.mark.parametrize("name", ["household-table", "tall-deep-shelf"])
def test_the_case_succeeds_without_collision_within_2_cm(tmp_path, name):
    res = mobman_run(tmp_path, "--scenario", str(CASES / f"{name}.toml"))
    m = metrics_of(tmp_path)
    assert res.returncode == 0 and m["success"], res.stdout + res.stderr
    assert m["collisions"] == 0, m["collision_events"]  # the held object included (docs/simulator.md)
    for task in m["tasks"]:
        assert task["placed"] and task["failure"] is None, task
        assert task["place_error_m"] <= PLACE_ERROR_MAX, task
        assert task["attempts"] >= 1 and task["arrival_to_grasp_s"] is not None
    for name_, obj in m["objects"].items():
        assert obj["pushed_m"] <= DISTURBED_MAX, (name_, obj)  # shoved by the robot while it was not held
        if not obj["picked"]:
            assert obj["displacement_m"] <= DISTURBED_MAX, (name_, obj)
    clearance = m["min_clearance_m"]
    assert clearance["gripper"] > 0.0 and clearance["arm"] > 0.0 and clearance["held_object"] > 0.0


def test_an_object_out_of_reach_from_every_stand_point_fails_at_once(tmp_path):
    res = mobman_run(tmp_path, "--scenario", str(CASES / "unreachable.toml"))
    m = metrics_of(tmp_path)
    assert res.returncode == 1 and not m["success"]
    assert m["ended_by"] == "done"  # the coordinator gave up, the run did not time out
    assert m["sim_time_s"] < 5.0  # max_time is 120 s
    (task,) = m["tasks"]
    assert task["failure"] == "unreachable_stand_point" and not task["picked"] and task["attempts"] == 0
