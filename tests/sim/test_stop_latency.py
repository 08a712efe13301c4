"""Stop latency after a commander fault, over real Zenoh: the simulator (realtime) and a stand-in
platform_control in its own process (tests/sim/commander_process.py), killed or frozen at 0.4 m/s.
Measured in simulated time from the simulator's own truth/state, never in wall time."""

from __future__ import annotations

import os
import signal

import pytest

from tests.conftest import wait_until

pytestmark = pytest.mark.integration
SPEED = 0.4  # m/s


def _first(states, predicate, after: float):
    return next((m for m in states if m["t"] > after and predicate(m)), None)


@pytest.mark.parametrize("fault", ["SIGKILL", "SIGSTOP"])
def test_a_dead_or_frozen_commander_leaves_the_base_at_rest_within_half_a_second(fault, bus, launch, collector):
    bus.subscribe("truth/state", collector)
    commander = launch("tests.sim.commander_process", str(SPEED))
    launch("sim", "--time-mode", "realtime", "--wait-for", "platform_control", "--camera-every", "0")
    states = lambda: collector.messages("truth/state")  # noqa: E731
    wait_until(lambda: any(abs(m["v"] - SPEED) < 1e-6 for m in states()[-5:]) and len(states()) > 30,
               timeout=90, what="the base cruising at 0.4 m/s")
    os.kill(commander.proc.pid, getattr(signal, fault))
    t_fault = states()[-1]["t"]  # sim time when the fault struck (or a little after)
    wait_until(lambda: states()[-1]["t"] > t_fault + 1.5, timeout=60, what="1.5 s of sim time after the fault")
    # from the last command the sim applied to the first state at rest, both in the sim's own time
    last_cmd = max(m["wheel_cmd_t"] for m in states())
    rest = _first(states(), lambda m: abs(m["v"]) < 1e-9, last_cmd)
    assert rest is not None
    stop_s = rest["t"] - last_cmd
    print(f"{fault}: at rest {stop_s:.2f} s (sim time) after the commander's last command, from {SPEED} m/s")
    assert stop_s <= 0.5
    if fault == "SIGSTOP":  # thawed: it drives again
        os.kill(commander.proc.pid, signal.SIGCONT)
        t_rest = rest["t"]
        wait_until(lambda: _first(states(), lambda m: m["v"] > 0.1, t_rest + 0.1), timeout=60, what="moving again")
