"""plan/route in the run's outputs: the recorder keeps each distinct route, metrics.json counts them,
trajectory.png draws them."""

import numpy as np

from shared import keys, messages
from shared.evaluation import RunRecorder
from shared.figures import plot_trajectory
from shared.scenario import DEFAULT_SCENARIO, load_scenario


def _route(wp, status="following", recoveries=0, replans=1):
    return messages.validate(keys.ROUTE, {
        "stamp": 0.0, "seq": 0, "tick": 0, "status": status, "waypoints": np.ravel(wp).tolist(), "next": 1,
        "length": 1.0, "target": list(wp[-1]), "recoveries": recoveries, "replans": replans, "reason": ""})


def test_the_recorder_keeps_distinct_routes_and_reports_them(tmp_path):
    rec = RunRecorder(load_scenario(DEFAULT_SCENARIO))
    a = [[1.0, 3.0], [3.12, 3.0]]
    b = [[3.12, 3.0], [3.15, 1.85], [5.8, 0.85], [6.2, 1.5]]
    for msg in (_route(a), _route(a), _route(b, replans=2), _route(b, status="idle", recoveries=1, replans=2)):
        rec.on_message(keys.ROUTE, msg)
    assert [len(r) for r in rec.routes] == [2, 4]
    for tick in range(3):
        rec.on_message(keys.TRUTH_STATE, {"tick": tick, "stamp": 0.05 * tick, "t": 0.05 * tick, "x": 1.0 + 0.1 * tick,
                                          "y": 3.0, "theta": 0.0})
    m = rec.metrics(1.0, "done")
    assert m["route"] == {"routes_planned": 2, "replans": 2, "recoveries": 1, "final_status": "idle",
                          "unreachable_reason": ""}
    rows = [{"t": 0.05 * k, "true_x": 1.0 + 0.1 * k, "true_y": 3.0, "est_x": 1.0, "est_y": 3.0} for k in range(3)]
    out = plot_trajectory(rec.scenario, rows, [], [], tmp_path / "t.png", routes=rec.routes)
    assert out.stat().st_size > 1000


def test_without_the_route_layer_metrics_say_none():
    rec = RunRecorder(load_scenario(DEFAULT_SCENARIO))
    assert rec.metrics(1.0, "done")["route"] is None
