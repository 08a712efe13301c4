"""Closed loop over real Zenoh: sim + arm_control + perception converge on the marker (paper §V-A).

From 5 cm lateral and 10 cm depth offset the tool must end within 5 mm laterally and 1 cm in
depth of the pre-grasp alignment, measured on the simulator's ground truth; the harness is in
closed_loop.py (also used by tests/bench/bench_perception.py --closed-loop).
"""

from __future__ import annotations

import pytest

from tests.conftest import wait_until
from tests.perception.closed_loop import DEPTH_TOL, LATERAL_TOL, Driver, chain_args, make_scenario

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_servo_converges_from_lateral_and_depth_offset(bus, launch, tmp_path):
    scenario, start = make_scenario(tmp_path)
    driver = Driver(bus, start)  # subscribed before the simulator's first tick
    alive = {}
    bus.watch_liveliness("alive/*", lambda suffix, up: alive.__setitem__(suffix.split("/", 1)[1], up))
    procs = {module: launch(module, *args) for module, args in chain_args(scenario).items()}
    wait_until(lambda: all(alive.get(n) for n in ("sim", "perception", "arm_control")), 60,
               what="sim, perception and arm_control alive")
    result = driver.run(max_sim_s=12.0, hold_s=1.0)
    for module, proc in procs.items():
        assert proc.proc.poll() is None, f"{module} died:\n{proc.output()[-2000:]}"
    first = result.history[0]
    assert first[1] > 0.04 and abs(first[2] - 0.10) < 0.01, f"did not start at the offset: {first}"  # 10 cm too far
    assert result.converged, (
        f"not aligned after {result.ticks} ticks: lateral {result.final_lateral_m * 1e3:.1f} mm, "
        f"depth {result.final_depth_m * 1e3:.1f} mm; history tail {result.history[-5:]}")
    assert result.final_lateral_m < LATERAL_TOL and abs(result.final_depth_m) < DEPTH_TOL
    # The error shrinks: after the first second it is well below the start error.
    after_1s = [h for h in result.history if h[0] >= result.history[0][0] + 1.0][0]
    assert after_1s[1] < first[1] and abs(after_1s[2]) < abs(first[2])
