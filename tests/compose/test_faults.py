"""Tests 2 and 3: container faults mid-mission stop the robot, and the mission still completes.

One real-time mission (the default scenario, the root docker-compose.yml)
carries both faults, in the order the mission moves things:

3. while the platform drives (approach), the platform_control container is
   disconnected from the compose network: the platform must come to rest
   within 0.5 s of simulated time and stay at rest while cut off; the
   container is reconnected and the platform moves on;
2. while the arm moves (max |qd| > 0.05 rad/s, any phase), the arm_control container is
   killed (SIGKILL): the arm must hold still within 0.5 s, as seen on
   truth/state; the container is started again and the arm moves on;

then the mission must end with success in metrics.json. Judged by ground
truth (truth/state v, omega, qd) received from the compose router. Both
faults are measured before anything is asserted, so one run reports both.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from tests.compose.conftest import COLD_BUILD_TIMEOUT_S

from tests.compose.test_mission import MISSION_WALL_BUDGET_S, STARTUP_BUDGET_S, wait_for_metrics
from tests.compose.watch import StackWatcher, arm_still, last_before, platform_still, stays, stop_latency
from tests.conftest import wait_until

pytestmark = [pytest.mark.compose, pytest.mark.slow, pytest.mark.timeout(COLD_BUILD_TIMEOUT_S + 900)]

STOP_WITHIN_S = 0.5  # simulated seconds, the requirement of issue 10
CUT_OFF_S = 3.0  # how long a fault lasts (wall s), longer than the bus lease (2 s)
ARM_MOVING_QD = 0.05  # rad/s: clearly commanded motion, far above the still threshold


def latest_truth(watch):
    msg = watch.last("truth/state")
    return msg if msg is not None else {"v": 0.0, "omega": 0.0, "qd": np.zeros(7), "t": 0.0}


def fault_and_measure(watch, inject, still, recover) -> dict:
    """Inject a fault, watch ground truth for CUT_OFF_S, recover; what the robot did meanwhile."""
    at = time.monotonic()
    inject()
    time.sleep(CUT_OFF_S)
    truth = watch.samples("truth/state")
    recover()
    latency = stop_latency(truth, at, still)
    state = last_before(truth, at) or {}
    return {
        "stop": latency,
        "held": latency.wall_s is not None and stays(truth, at + latency.wall_s, at + CUT_OFF_S, still),
        "v": round(float(state.get("v", float("nan"))), 3),
        "max_qd": round(float(np.max(np.abs(state.get("qd", np.zeros(7))))), 3),
    }


def test_faults_stop_the_robot_and_the_mission_completes(compose):
    compose.run("up", "-d")
    with StackWatcher(compose.router_endpoint) as watch:
        wait_until(lambda: watch.last("clock"), timeout=STARTUP_BUDGET_S, interval=0.1, what="the first clock tick")

        # test 3: network cut of platform_control while the platform drives
        wait_until(lambda: abs(latest_truth(watch)["v"]) > 0.05, timeout=180, interval=0.05, what="the platform to drive")
        platform, network = compose.container("platform_control"), compose.network()
        cut = fault_and_measure(
            watch,
            inject=lambda: network.disconnect(platform, force=True),
            still=platform_still,
            recover=lambda: network.connect(platform, aliases=["platform_control"]),
        )
        print(f"platform_control cut off at v = {cut['v']} m/s: {cut['stop']}, held: {cut['held']}")

        # test 2: kill arm_control while the arm moves
        def arm_moving():
            return float(np.max(np.abs(latest_truth(watch)["qd"]))) > ARM_MOVING_QD

        wait_until(arm_moving, timeout=300, interval=0.05, what="the arm to move")
        arm = compose.container("arm_control")

        def restart_arm():
            arm.reload()
            if arm.status != "running":  # docker does not restart a container it was told to kill
                arm.start()

        kill = fault_and_measure(watch, inject=arm.kill, still=arm_still, recover=restart_arm)
        print(f"arm_control killed at max |qd| = {kill['max_qd']} rad/s: {kill['stop']}, held: {kill['held']}")

        metrics = wait_for_metrics(compose, MISSION_WALL_BUDGET_S)
    print(f"mission after the faults: success={metrics.get('success')}")

    assert cut["stop"].sim_s is not None, "the platform never came to rest while platform_control was cut off"
    assert cut["held"], "the platform moved again while platform_control was cut off"
    assert cut["stop"].sim_s <= STOP_WITHIN_S, f"platform rest after {cut['stop']} (from v = {cut['v']} m/s)"
    assert kill["stop"].sim_s is not None, "the arm never held still after arm_control died"
    assert kill["held"], "the arm moved while arm_control was dead"
    assert kill["stop"].sim_s <= STOP_WITHIN_S, f"arm still after {kill['stop']} (from max |qd| = {kill['max_qd']} rad/s)"
    assert metrics["success"] is True, json.dumps(metrics, indent=1)[:3000]
