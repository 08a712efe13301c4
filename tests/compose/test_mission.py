"""Test 1: `docker compose up` runs the default scenario in real time to a successful end.

The stack is the root docker-compose.yml as a user runs it (own project name,
router port and run folder); the outputs must appear in the host folder
./runs/<run> through the bind mount.
"""

from __future__ import annotations

import json
import os
import time

import pytest

from tests.compose.conftest import COLD_BUILD_TIMEOUT_S

from tests.compose.watch import StackWatcher
from tests.conftest import wait_until

pytestmark = [pytest.mark.compose, pytest.mark.slow, pytest.mark.timeout(COLD_BUILD_TIMEOUT_S + 900)]

# Wall-clock budget of one mission. The paper scenario allows 180 simulated s;
# in real time a loaded host runs the simulator slower than the wall clock
# (it never bursts to catch up), so allow more wall time than that.
MISSION_WALL_BUDGET_S = float(os.environ.get("MOBMAN_COMPOSE_MISSION_BUDGET_S", 420.0))
STARTUP_BUDGET_S = 240.0


def wait_for_metrics(compose, budget_s: float) -> dict:
    path = compose.run_dir / "metrics.json"

    def ready():
        if path.exists() and path.stat().st_size > 0:
            try:
                return json.loads(path.read_text())
            except json.JSONDecodeError:
                return None  # still being written
        return None

    try:
        return wait_until(ready, timeout=budget_s, interval=1.0, what=f"{path}")
    except AssertionError:
        print(compose.logs(80))
        raise


def test_compose_up_completes_the_mission(compose):
    started = time.monotonic()
    compose.run("up", "-d")
    with StackWatcher(compose.router_endpoint) as watch:
        wait_until(lambda: watch.last("clock"), timeout=STARTUP_BUDGET_S, interval=0.1, what="the first clock tick")
        first_tick_s = time.monotonic() - started
        print(f"up -> first tick: {first_tick_s:.1f} s")
        assert watch.last("clock")["mode"] == "realtime"
        metrics = wait_for_metrics(compose, MISSION_WALL_BUDGET_S)
    print(f"mission: success={metrics.get('success')} sim_time_s={metrics.get('sim_time_s')} wall_time_s={metrics.get('wall_time_s')}")
    assert metrics["scenario"] == "paper-bottle-to-box"
    assert metrics["success"] is True, json.dumps(metrics, indent=1)[:3000]
    assert all(t["placed"] for t in metrics["tasks"])
    for name in ("timeline.csv", "weights.png", "trajectory.png"):
        assert (compose.run_dir / name).stat().st_size > 0, name
