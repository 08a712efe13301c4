"""Tests 2 and 3: container faults mid-mission stop the robot, and the mission still completes.

One real-time mission (the default scenario, the root docker-compose.yml)
carries both faults, in the order the mission moves things:

3. while the platform drives (approach), the platform_control container is
   disconnected from the compose network: the platform must come to rest
   within 0.5 s of simulated time and stay at rest while cut off; the
   container is reconnected and the platform moves on;
2. while the arm moves (a manipulation phase), the arm_control container is
   killed (SIGKILL): the arm must hold still within 0.5 s, as seen on
   truth/state; the container is started again and the arm moves on;

then the mission must end with success in metrics.json. Judged by ground
truth (truth/state v, omega, qd) received from the compose router.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from tests.compose.test_mission import MISSION_WALL_BUDGET_S, STARTUP_BUDGET_S, wait_for_metrics
from tests.compose.watch import StackWatcher, arm_still, platform_still, stays, stop_latency
from tests.conftest import wait_until

pytestmark = [pytest.mark.compose, pytest.mark.slow]

STOP_WITHIN_S = 0.5  # simulated seconds, the requirement of issue 10
CUT_OFF_S = 3.0  # how long a fault lasts (wall s), longer than the bus lease (2 s)
ARM_PHASES = ("reach", "close", "lift", "release", "withdraw")


def latest_truth(watch):
    msg = watch.last("truth/state")
    return msg if msg is not None else {"v": 0.0, "omega": 0.0, "qd": np.zeros(7), "t": 0.0}


def test_faults_stop_the_robot_and_the_mission_completes(compose):
    compose.run("up", "-d")
    report = {}
    with StackWatcher(compose.router_endpoint) as watch:
        wait_until(lambda: watch.last("clock"), timeout=STARTUP_BUDGET_S, interval=0.1, what="the first clock tick")

        # --- test 3: network cut of platform_control while the platform drives ---------------
        wait_until(lambda: abs(latest_truth(watch)["v"]) > 0.1, timeout=120, interval=0.05, what="the platform to drive")
        platform = compose.container("platform_control")
        network = compose.network()
        cut_at = time.monotonic()
        network.disconnect(platform, force=True)
        time.sleep(CUT_OFF_S)
        truth = watch.samples("truth/state")
        report["platform_stop"] = stop_latency(truth, cut_at, platform_still)
        rested = report["platform_stop"].wall_s
        held = rested is not None and stays(truth, cut_at + rested, time.monotonic(), platform_still)
        network.connect(platform, aliases=["platform_control"])
        print(f"platform stop after network cut: {report['platform_stop']}")
        assert report["platform_stop"].sim_s is not None, "the platform never came to rest while cut off"
        assert held, "the platform moved again while platform_control was cut off"
        assert report["platform_stop"].sim_s <= STOP_WITHIN_S, report["platform_stop"]

        # --- test 2: kill arm_control while the arm moves -----------------------------------
        def arm_moving():
            return watch.phase() in ARM_PHASES and not arm_still(latest_truth(watch))

        wait_until(arm_moving, timeout=240, interval=0.05, what="the arm to move in a manipulation phase")
        arm = compose.container("arm_control")
        killed_at = time.monotonic()
        arm.kill()
        time.sleep(CUT_OFF_S)
        truth = watch.samples("truth/state")
        report["arm_stop"] = stop_latency(truth, killed_at, arm_still)
        rested = report["arm_stop"].wall_s
        held = rested is not None and stays(truth, killed_at + rested, time.monotonic(), arm_still)
        arm.reload()
        if arm.status != "running":  # docker does not restart a container it was told to kill
            arm.start()
        print(f"arm stop after kill: {report['arm_stop']}")
        assert report["arm_stop"].sim_s is not None, "the arm never held still after arm_control died"
        assert held, "the arm moved while arm_control was dead"
        assert report["arm_stop"].sim_s <= STOP_WITHIN_S, report["arm_stop"]

        metrics = wait_for_metrics(compose, MISSION_WALL_BUDGET_S)
    print(f"faults: {report}; mission success={metrics.get('success')}")
    assert metrics["success"] is True, json.dumps(metrics, indent=1)[:3000]
