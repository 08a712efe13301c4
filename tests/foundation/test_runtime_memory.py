"""The runtime's lockstep logic on the in-memory transport (shared/transport.py): fast, no network.

The same ServiceRunner and TickInbox as over Zenoh (tests/foundation/
test_runtime_integration.py keeps the real-Zenoh path covered); here a
MemoryHub carries the messages, so each case runs in milliseconds.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import pytest

from shared import keys
from shared.bus import Bus, BusSettings
from shared.runtime import MAX_BUFFERED_TICKS, Input, Node, Service, Settings, StepContext
from shared.transport import MemoryHub, key_matches
from tests.conftest import wait_until


class Echo(Service):
    """Steps on odometry (required) and the plan one tick late (lag 1); publishes what it saw."""

    name = "echo"
    inputs = {keys.ODOM: Input(), keys.PLAN: Input(lag=1, required=False)}

    def __init__(self, settings):
        super().__init__(settings)
        self.contexts: list[StepContext] = []

    def step(self, ctx: StepContext) -> dict[str, dict]:
        self.contexts.append(ctx)
        return {keys.telemetry("echo", "seen"): {"tick": ctx.tick, "fresh": sorted(ctx.fresh_keys)}}


def odom(**kw) -> dict:
    return dict(v_left=0.0, v_right=0.0, dist_left=0.0, dist_right=0.0, yaw_rate=0.0, pitch=0.0, **kw)


@pytest.fixture
def hub():
    return MemoryHub()


def bus_on(hub: MemoryHub, name: str) -> Bus:
    return Bus(BusSettings(robot="mem"), name=name, transport=hub.transport())


def echo_running(hub: MemoryHub, settings: Settings):
    """An Echo service with ``settings`` on its own thread: yields (service, node), then stops it."""
    service = Echo(settings)
    node = Node(settings, install_signals=False, announce=False, bus_factory=lambda s, n: bus_on(hub, n))
    node.__enter__()
    service.activate(node)
    node.announce()
    thread = threading.Thread(target=service.run, args=(node,), daemon=True)
    thread.start()
    yield service, node
    node.stopping.set()
    thread.join(5)
    node.__exit__(None, None, None)


@pytest.fixture
def running(hub):
    """An Echo service on its own thread, in lockstep, with a 0.3 s lockstep timeout."""
    yield from echo_running(hub, Settings(name="echo", bus=BusSettings(robot="mem"), lockstep_timeout=0.3))


def test_key_expressions_match_as_zenoh_does():
    assert key_matches("mobman/r/*", "mobman/r/clock")
    assert not key_matches("mobman/r/*", "mobman/r/sensor/odom")
    assert key_matches("mobman/r/**", "mobman/r/sensor/odom")
    assert key_matches("mobman/**/odom", "mobman/r/sensor/odom")
    assert not key_matches("mobman/r/alive/*", "mobman/q/alive/sim")


def test_lockstep_steps_once_per_tick_when_its_inputs_are_in(hub, running):
    service, node = running
    with bus_on(hub, "sim") as sim:
        for tick in range(3):
            sim.publish(keys.ODOM, odom(), stamp=tick * 0.05, tick=tick)
            sim.publish(keys.CLOCK, {"tick": tick, "dt": 0.05, "mode": "lockstep"}, stamp=tick * 0.05, tick=tick)
            wait_until(lambda t=tick: len(service.contexts) == t + 1, 5, what=f"step of tick {tick}")
    assert [c.tick for c in service.contexts] == [0, 1, 2]
    assert all(c.fresh(keys.ODOM) for c in service.contexts)
    assert node.health.counters.get("lockstep_timeouts", 0) == 0


def test_a_clock_without_its_input_waits_then_steps_stale_and_counts_the_timeout(hub, running):
    service, node = running
    with bus_on(hub, "sim") as sim:
        sim.publish(keys.CLOCK, {"tick": 0, "dt": 0.05, "mode": "lockstep"}, stamp=0.0, tick=0)
        time.sleep(0.1)
        assert service.contexts == []  # still waiting for sensor/odom of tick 0
        wait_until(lambda: len(service.contexts) == 1, 5, what="the stale step after the timeout")
    assert not service.contexts[0].fresh(keys.ODOM)
    assert node.health.counters["lockstep_timeouts"] == 1


def test_an_absent_input_costs_one_timeout_not_one_per_tick(hub, running):
    service, node = running
    with bus_on(hub, "sim") as sim:
        for tick in range(4):
            sim.publish(keys.CLOCK, {"tick": tick, "dt": 0.05, "mode": "lockstep"}, stamp=tick * 0.05, tick=tick)
            wait_until(lambda t=tick: len(service.contexts) == t + 1, 5, what=f"step of tick {tick}")
        # the first tick waited the whole timeout; the next three only ABSENT_WAIT_S each
        assert node.health.counters["lockstep_timeouts"] == 1
        assert all(not c.fresh(keys.ODOM) for c in service.contexts)
        sim.publish(keys.ODOM, odom(), stamp=0.2, tick=4)
        sim.publish(keys.CLOCK, {"tick": 4, "dt": 0.05, "mode": "lockstep"}, stamp=0.2, tick=4)
        wait_until(lambda: len(service.contexts) == 5, 5, what="step of tick 4")
    assert service.contexts[-1].fresh(keys.ODOM)


def test_a_lagged_input_is_taken_from_the_tick_before(hub, running):
    service, _node = running
    plan = {"phase": "approach", "task": 0, "platform_target": None, "tool_target": None, "visual_servo": False}
    with bus_on(hub, "coordinator") as coord, bus_on(hub, "sim") as sim:
        coord.publish(keys.PLAN, plan, stamp=0.0, tick=0)
        sim.publish(keys.ODOM, odom(), stamp=0.05, tick=1)
        sim.publish(keys.CLOCK, {"tick": 1, "dt": 0.05, "mode": "lockstep"}, stamp=0.05, tick=1)
        wait_until(lambda: len(service.contexts) == 1, 5, what="step of tick 1")
    ctx = service.contexts[0]
    assert ctx.inputs[keys.PLAN]["tick"] == 0 and ctx.fresh(keys.PLAN)


def test_liveliness_is_seen_and_withdrawn_when_a_session_closes(hub, running):
    service, _node = running
    other = bus_on(hub, "sim").open()
    other.declare_token(keys.alive("sim"))
    with bus_on(hub, "probe") as probe:
        probe.publish(keys.ODOM, odom(), stamp=0.0, tick=0)
        probe.publish(keys.CLOCK, {"tick": 0, "dt": 0.05, "mode": "lockstep"}, stamp=0.0, tick=0)
        wait_until(lambda: len(service.contexts) == 1, 5, what="step of tick 0")
        assert {"sim", "echo"} <= service.contexts[0].alive
        other.close()
        probe.publish(keys.ODOM, odom(), stamp=0.05, tick=1)
        probe.publish(keys.CLOCK, {"tick": 1, "dt": 0.05, "mode": "lockstep"}, stamp=0.05, tick=1)
        wait_until(lambda: len(service.contexts) == 2, 5, what="step of tick 1")
    assert "sim" not in service.contexts[1].alive


def test_outputs_and_drops_go_through_the_bus_checks(hub, running):
    _service, _node = running
    seen: list[dict] = []
    with bus_on(hub, "listener") as listener, bus_on(hub, "sim") as sim:
        listener.subscribe(keys.telemetry("echo", "seen"), lambda _k, m: seen.append(m))
        sim.publish_bytes(keys.ODOM, b"\x93\x01\x02\x03")  # a msgpack list, not a map: dropped by the service
        sim.publish(keys.ODOM, odom(), stamp=0.0, tick=0)
        sim.publish(keys.CLOCK, {"tick": 0, "dt": 0.05, "mode": "lockstep"}, stamp=0.0, tick=0)
        wait_until(lambda: seen, 5, what="the echo's output")
    assert seen[0]["tick"] == 0 and keys.ODOM in seen[0]["fresh"]
    assert _node.bus.drops.snapshot().get("wrong_type", 0) + _node.bus.drops.snapshot().get("undecodable", 0) == 1


def _tick(sim: Bus, tick: int) -> None:
    sim.publish(keys.ODOM, odom(), stamp=tick * 0.05, tick=tick)
    sim.publish(keys.CLOCK, {"tick": tick, "dt": 0.05, "mode": "lockstep"}, stamp=tick * 0.05, tick=tick)


def test_a_backwards_clock_resets_a_service_only_when_the_simulator_restarted(hub, running):
    service, node = running
    with bus_on(hub, "sim") as sim:
        sim.declare_authority("sim")
        for tick in range(3):
            _tick(sim, tick)
            wait_until(lambda t=tick: len(service.contexts) == t + 1, 5, what=f"step of tick {tick}")
        # one message going back, from the very session that ticks: not a restart
        sim.publish(keys.CLOCK, {"tick": 0, "dt": 0.05, "mode": "lockstep"}, stamp=0.0, tick=0)
        _tick(sim, 3)
        wait_until(lambda: len(service.contexts) == 4, 5, what="tick 3")
        assert node.health.counters["clock_not_forward"] == 1
    with bus_on(hub, "sim") as restarted:  # a new session: the simulator really restarted
        restarted.declare_authority("sim")
        _tick(restarted, 0)
        wait_until(lambda: len(service.contexts) == 5, 5, what="tick 0 of the new simulator")
    assert [c.tick for c in service.contexts] == [0, 1, 2, 3, 0]


@pytest.fixture
def running_realtime(hub):
    """An Echo service in real time at 1 Hz: a 0.6 s input wait after each clock, 2 s without a clock
    before the free-running timer takes over (long, so that a loaded machine cannot blur the cases)."""
    yield from echo_running(hub, Settings(name="echo", bus=BusSettings(robot="mem"), time_mode="realtime", rate=1.0))


def ticked(service: Echo) -> list[StepContext]:
    return [c for c in service.contexts if c.tick is not None]


def test_realtime_with_a_clock_steps_when_the_ticks_inputs_are_in(hub, running_realtime):
    service, node = running_realtime
    with bus_on(hub, "sim") as sim:
        for tick in range(3):
            sim.publish(keys.CLOCK, {"tick": tick, "dt": 1.0, "mode": "realtime"}, stamp=float(tick), tick=tick)
            sim.publish(keys.ODOM, odom(), stamp=float(tick), tick=tick)  # the sensor after its clock, as the sim sends
            wait_until(lambda t=tick: len(ticked(service)) == t + 1, 5, what=f"step of tick {tick}")
    steps = ticked(service)
    assert [c.tick for c in steps] == [0, 1, 2]
    assert all(c.mode == "realtime" and c.fresh(keys.ODOM) for c in steps)
    assert [c.inputs[keys.ODOM]["tick"] for c in steps] == [0, 1, 2]  # the tick's own reading, not an older one
    assert node.health.counters.get("realtime_input_waits_expired", 0) == 0


def test_realtime_a_clock_without_its_input_steps_after_the_wait_and_counts_it(hub, running_realtime):
    service, node = running_realtime
    with bus_on(hub, "sim") as sim:
        sim.publish(keys.CLOCK, {"tick": 0, "dt": 1.0, "mode": "realtime"}, stamp=0.0, tick=0)
        wait_until(lambda: len(ticked(service)) == 1, 5, what="the step of tick 0 after the input wait")
    assert not ticked(service)[0].fresh(keys.ODOM)
    assert node.health.counters["realtime_input_waits_expired"] == 1


def test_realtime_late_ticks_are_skipped_for_the_newest(hub, running_realtime):
    service, node = running_realtime
    with bus_on(hub, "sim") as sim:
        for tick in range(3):  # tick 0 and 1 never get their odometry: their moment passes
            sim.publish(keys.CLOCK, {"tick": tick, "dt": 1.0, "mode": "realtime"}, stamp=float(tick), tick=tick)
        sim.publish(keys.ODOM, odom(), stamp=2.0, tick=2)
        wait_until(lambda: len(ticked(service)) == 1, 5, what="the step of tick 2")
    assert ticked(service)[0].tick == 2 and ticked(service)[0].fresh(keys.ODOM)
    assert node.health.counters["realtime_ticks_skipped"] == 2


def test_realtime_without_a_clock_steps_on_its_own_timer(hub):
    settings = Settings(name="echo", bus=BusSettings(robot="mem"), time_mode="realtime", rate=20.0)
    service = Echo(settings)
    with Node(settings, install_signals=False, announce=False, bus_factory=lambda s, n: bus_on(hub, n)) as node:
        service.activate(node)
        thread = threading.Thread(target=service.run, args=(node,), daemon=True)
        thread.start()
        wait_until(lambda: len(service.contexts) >= 3, 10, what="three timer steps")
        node.stopping.set()
        thread.join(5)
    assert all(c.tick is None and c.mode == "realtime" for c in service.contexts)


def test_the_tick_buffer_is_bounded(hub, running):
    service, _node = running
    with bus_on(hub, "sim") as sim:
        for tick in range(200):  # no clock: nothing consumes them
            sim.publish(keys.ODOM, odom(), stamp=tick * 0.05, tick=tick)
        wait_until(lambda: service._runner.inbox.latest.get(keys.ODOM, {}).get("tick") == 199, 5, what="the last odom")
    buffered = service._runner.inbox.by_tick[keys.ODOM]
    assert len(buffered) == MAX_BUFFERED_TICKS and min(buffered) == 200 - MAX_BUFFERED_TICKS


def test_realtime_timer_trigger_steps_on_its_timer_and_takes_tick_and_stamp_from_the_clock(hub):
    settings = Settings(name="echo", bus=BusSettings(robot="mem"), time_mode="realtime", rate=20.0, realtime_trigger="timer")
    runner = echo_running(hub, settings)
    service, node = next(runner)
    with bus_on(hub, "sim") as sim:
        sim.publish(keys.CLOCK, {"tick": 7, "dt": 0.05, "mode": "realtime"}, stamp=0.35, tick=7)
        wait_until(lambda: sum(1 for c in service.contexts if c.tick == 7) >= 3, 10, what="timer steps after the clock")
    next(runner, None)  # stop it
    assert node.health.counters.get("realtime_ticks_skipped", 0) == 0
    assert service._runner._pending == deque()  # the timer trigger never queues clocks
