"""The coordinator's safety supervisor: a frozen commander (outputs stop, token stays) and a second one."""

from __future__ import annotations

import numpy as np

from services.coordinator.service import Coordinator
from shared import keys, processes
from shared.runtime import StepContext, configure


def _ctx(fresh: set[str], conflicts: frozenset[str] = frozenset()) -> StepContext:
    inputs = {k: {"tick": 0} for k in Coordinator.inputs}
    return StepContext(10, 0.5, 0.05, "lockstep", inputs, frozenset(fresh), frozenset(processes.SUPERVISED),
                       np.random.default_rng(0), conflicts)


def test_a_frozen_commander_stops_the_robot_and_it_resumes_after_the_thaw():
    c = configure(Coordinator, [])
    everything = set(Coordinator.inputs)
    assert c._stop_reason(_ctx(everything - set(Coordinator.OUTPUTS))) is None  # before the first command: no fault
    assert c._stop_reason(_ctx(everything)) is None
    frozen = c._stop_reason(_ctx(everything - {keys.CMD_WHEELS}))  # platform_control froze: no cmd/wheels
    assert frozen == "commander silent: cmd/wheels"
    assert c._stop_reason(_ctx(everything)) is None  # thawed: its outputs are fresh again


def test_a_second_commander_stops_the_robot():
    c = configure(Coordinator, [])
    reason = c._stop_reason(_ctx(set(Coordinator.inputs), frozenset({processes.PLATFORM_CONTROL})))
    assert reason == "second commander: platform_control"
    assert c._stop_reason(_ctx(set(Coordinator.inputs), frozenset({"perception"}))) is None  # not a commander
