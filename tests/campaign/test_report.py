"""The report's statistics and its reading of failure causes from metrics.json."""

from __future__ import annotations

import pytest

from shared.campaign.report import LOCALIZATION_LOST_M, failure_cause, wilson_interval


@pytest.mark.parametrize("k, n, lo, hi", [(0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634), (1, 4, 0.0456, 0.6994),
                                          (98, 100, 0.9300, 0.9945), (20, 20, 0.8389, 1.0)])
def test_wilson_interval_matches_the_textbook_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)


def test_wilson_interval_holds_the_rate_and_narrows_with_more_runs():
    widths = []
    for n in (10, 100, 1000):
        lo, hi = wilson_interval(int(0.9 * n), n)
        assert lo < 0.9 < hi
        widths.append(hi - lo)
    assert widths[0] > widths[1] > widths[2]
    assert wilson_interval(0, 0) == (0.0, 1.0)


def metrics(**over) -> dict:
    """A metrics.json of a failed one-task run (docs/outputs.md), fields overridden."""
    base = {"success": False, "ended_by": "max_time", "collisions": 0, "collision_events": [],
            "tasks": [{"pick": "object1", "picked": False, "placed": False, "place_error_m": 2.1,
                       "t_picked_s": None, "t_placed_s": None}],
            "localization": {"max_position_error_m": 0.02}}
    return base | over


def task(**over) -> list[dict]:
    return [metrics()["tasks"][0] | over]


def test_causes_come_from_what_the_run_recorded():
    assert failure_cause({"success": True}, {}) is None
    assert failure_cause({}, {"exit_code": 2}) == "no metrics.json (exit code 2)"
    assert failure_cause(metrics(), {}) == "max_time: not picked"
    assert failure_cause(metrics(tasks=task(picked=True)), {}) == "max_time: picked, not placed"
    assert failure_cause(metrics(ended_by="done"), {}) == "done: a task not picked"
    assert failure_cause(metrics(ended_by="done", tasks=task(picked=True, t_placed_s=50.0, place_error_m=0.09)),
                         {}) == "placed off target"
    assert failure_cause(metrics(ended_by="service_died:arm_control"), {}) == "ended: service_died:arm_control"
    assert failure_cause(metrics(ended_by="wall_timeout"), {}) == "ended: wall_timeout"


def test_a_collision_names_the_part_and_the_kind_of_thing_touched():
    hit = metrics(collisions=2, collision_events=[{"kind": "collision", "part": "gripper", "with": "obstacle[3]", "t": 12.0},
                                                  {"kind": "collision", "part": "platform", "with": "wall[0]", "t": 20.0}])
    assert failure_cause(hit, {}) == "collision: gripper with obstacle"


def test_the_coordinators_own_failure_reason_wins_when_metrics_have_it():
    failed = metrics(tasks=task(failure="grasp_missed", attempts=3))
    assert failure_cause(failed, {}) == "task failure: grasp_missed"


def test_a_lost_localization_is_named():
    lost = metrics(localization={"max_position_error_m": LOCALIZATION_LOST_M + 0.3})
    assert failure_cause(lost, {}) == "localization lost"
