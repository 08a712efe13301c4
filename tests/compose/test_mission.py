"""Test 1: `docker compose up` runs the default scenario in real time to a successful end.

With the `viewer` profile on: a Foxglove WebSocket client on the host watches the live view in its
container during the mission (the mission must still succeed).

The stack is the root docker-compose.yml as a user runs it (own project name,
router port and run folder); the outputs must appear in the host folder
./runs/<run> through the bind mount.
"""

from __future__ import annotations

import json
import os
import time

import pytest

from shared import foxglove_convert as fc
from tests.compose.conftest import COLD_BUILD_TIMEOUT_S
from tests.compose.watch import StackWatcher
from tests.conftest import free_port, wait_until
from tests.viewer.foxglove_ws import watch as foxglove_watch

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
    # With the `viewer` profile: the live view runs in its container during the mission, published on
    # the host's 127.0.0.1, and a Foxglove client (the protocol's old subprotocol name) watches it.
    viewer_port = free_port()
    compose.env["MOBMAN_VIEWER_PORT"] = str(viewer_port)
    started = time.monotonic()
    compose.run("--profile", "viewer", "up", "-d")
    with StackWatcher(compose.router_endpoint) as watch:
        wait_until(lambda: watch.last("clock"), timeout=STARTUP_BUDGET_S, interval=0.1, what="the first clock tick")
        first_tick_s = time.monotonic() - started
        print(f"up -> first tick: {first_tick_s:.1f} s")
        assert watch.last("clock")["mode"] == "realtime"
        view = foxglove_watch(viewer_port, ("/scan", "/weights/top"), 3.0, wait_channels=fc.TOPICS, timeout=120,
                              subprotocols=("foxglove.websocket.v1",))
        print(f"viewer container: {len(view.channels)} channels; /scan {view.rate('/scan'):.1f} Hz, "
              f"/weights/top {view.rate('/weights/top'):.1f} Hz")
        assert view.server_info is not None and set(fc.TOPICS) <= set(view.channels)
        assert len(view.messages.get("/scan", [])) >= 10 and len(view.messages.get("/weights/top", [])) >= 10
        metrics = wait_for_metrics(compose, MISSION_WALL_BUDGET_S)
    print(f"mission: success={metrics.get('success')} sim_time_s={metrics.get('sim_time_s')} wall_time_s={metrics.get('wall_time_s')}")
    assert metrics["scenario"] == "paper-bottle-to-box"
    assert metrics["success"] is True, json.dumps(metrics, indent=1)[:3000]
    assert all(t["placed"] for t in metrics["tasks"])
    for name in ("timeline.csv", "weights.png", "trajectory.png"):
        assert (compose.run_dir / name).stat().st_size > 0, name
