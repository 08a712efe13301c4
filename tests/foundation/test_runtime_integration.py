"""The bus and the service runtime over real Zenoh sessions on loopback."""

import os
import signal
import sys
import time

import msgpack
import pytest

from shared.bus import Bus, BusSettings
from tests.conftest import Process, free_port, wait_until

pytestmark = pytest.mark.integration

PROBE = "tests.foundation.probe_service"


def odom(seq_hint=0.0, tick=None):
    return {"v_left": seq_hint, "v_right": 0.0, "dist_left": 0.0, "dist_right": 0.0, "yaw_rate": 0.0, "pitch": 0.0, "tick": tick}


def wait_alive(bus, collector_alive: dict, name, timeout=15):
    wait_until(lambda: collector_alive.get(name) is True, timeout, what=f"alive/{name}")


@pytest.fixture
def alive(bus):
    state = {}
    bus.watch_liveliness("alive/*", lambda suffix, up: state.__setitem__(suffix.split("/", 1)[1], up))
    return state


def test_valid_messages_flow_through_the_router_in_realtime(bus, launch, collector, alive):
    launch(PROBE, "--time-mode", "realtime", "--rate", "50")
    wait_alive(bus, alive, "probe")
    bus.subscribe("telemetry/probe/echo", collector)
    for i in range(20):
        bus.publish("sensor/odom", odom(i * 0.01))
        time.sleep(0.02)
    wait_until(lambda: any(m.get("v_left") == pytest.approx(0.19) for m in collector.messages()), what="echo of the last odom")
    last = collector.last()
    assert last["mode"] == "realtime" and last["fresh"] is True


def test_malformed_payloads_are_dropped_counted_and_service_keeps_serving(bus, launch, collector, alive):
    launch(PROBE, "--time-mode", "realtime", "--rate", "50")
    wait_alive(bus, alive, "probe")
    bus.subscribe("telemetry/probe/echo", collector)
    health = {}
    bus.subscribe("health/probe", lambda k, m: health.update(m))
    good = dict(odom(0.5), stamp=1.0, seq=0, tick=None)
    bad_payloads = {
        "undecodable": [os.urandom(64), b"\xc1", b"", msgpack.packb([1, 2, 3])],
        "wrong_type": [msgpack.packb(dict(good, v_left="x")), msgpack.packb(dict(good, seq="one"))],
        "not_finite": [msgpack.packb(dict(good, v_left=float("nan"))), msgpack.packb(dict(good, yaw_rate=float("inf")))],
        "missing_field": [msgpack.packb({"stamp": 1.0, "seq": 0})],
        "too_large": [b"\x00" * (10 * 1024 * 1024)],
    }
    for reason, payloads in bad_payloads.items():
        for p in payloads:
            bus.publish_bytes("sensor/odom", p)
    for i in range(10):
        bus.publish("sensor/odom", odom(0.7))
        time.sleep(0.02)
    wait_until(lambda: any(m.get("v_left") == pytest.approx(0.7) for m in collector.messages()), what="valid odom after garbage")

    def counted():
        drops = health.get("drops", {})
        return all(drops.get(r, 0) >= len(p) for r, p in bad_payloads.items())

    try:
        wait_until(counted, timeout=10, what="drops counted by reason")
    except AssertionError:
        raise AssertionError(f"drops on health/probe: {health.get('drops')}, expected {[(r, len(p)) for r, p in bad_payloads.items()]}")


def test_wrong_shapes_are_dropped_by_reason(bus, robot_name, router):
    received, drops_seen = [], []
    with Bus(BusSettings(robot=robot_name, mode="client", connect=[router.endpoint]), name="listener") as listener:
        listener.subscribe("sensor/joints", lambda k, m: received.append(m))
        time.sleep(0.5)
        base = {"stamp": 0.0, "seq": 0, "tick": 1}
        bus.publish_bytes("sensor/joints", msgpack.packb(dict(base, q=[0.0] * 6, qd=[0.0] * 7)))
        bus.publish_bytes("sensor/joints", msgpack.packb(dict(base, q=[[0.0]] * 7, qd=[0.0] * 7)))
        bus.publish("sensor/joints", {"q": [0.1] * 7, "qd": [0.0] * 7})
        wait_until(lambda: received, what="the valid joints message")
        wait_until(lambda: listener.drops.snapshot().get("wrong_shape") == 2, what="two wrong_shape drops")
    assert len(received) == 1 and received[0]["q"].shape == (7,)


def test_lockstep_waits_for_inputs_of_the_tick_then_times_out_stale(bus, launch, collector, alive):
    launch(PROBE, "--time-mode", "lockstep", "--lockstep-timeout", "0.5")
    wait_alive(bus, alive, "probe")
    bus.subscribe("telemetry/probe/echo", collector)
    time.sleep(0.3)
    bus.publish("clock", {"tick": 0, "dt": 0.05, "mode": "lockstep"}, stamp=0.0, tick=0)
    time.sleep(0.1)
    assert collector.messages() == []  # odom of tick 0 not there yet: no step
    bus.publish("sensor/odom", odom(0.3, tick=0), stamp=0.0)
    first = wait_until(lambda: collector.messages(), what="step of tick 0")
    assert first[0]["tick"] == 0 and first[0]["fresh"] is True and first[0]["v_left"] == pytest.approx(0.3)
    # tick 1 never gets its odometry: after the timeout the step runs with the input stale
    bus.publish("clock", {"tick": 1, "dt": 0.05, "mode": "lockstep"}, stamp=0.05, tick=1)
    second = wait_until(lambda: [m for m in collector.messages() if m["tick"] == 1], timeout=5, what="timed-out step of tick 1")
    assert second[0]["fresh"] is False


def test_service_options_default_from_the_environment(bus, launch, collector, alive):
    launch(PROBE, "--time-mode", "realtime", env={"MOBMAN_LABEL": "from-env"})
    wait_alive(bus, alive, "probe")
    bus.subscribe("telemetry/probe/echo", collector)
    wait_until(lambda: collector.messages(), what="any echo")
    assert collector.last()["label"] == "from-env"


def test_sigterm_stops_within_2s_with_exit_0_and_token_disappears(bus, launch, alive):
    p = launch(PROBE, "--time-mode", "realtime")
    wait_alive(bus, alive, "probe")
    t0 = time.monotonic()
    p.proc.send_signal(signal.SIGTERM)
    code = p.proc.wait(10)
    elapsed = time.monotonic() - t0
    assert code == 0, p.output()
    assert elapsed < 2.0, f"took {elapsed:.2f} s"
    wait_until(lambda: alive.get("probe") is False, timeout=2, what="token gone after clean stop")


def test_a_stop_that_hangs_ends_in_an_exit_after_the_grace_period(bus, launch, alive):
    # a Node whose work never looks at `stopping`; its grace period shortened to 1 s
    p = launch("tests.foundation.hung_node", "1.0")
    wait_alive(bus, alive, "hung")
    p.proc.send_signal(signal.SIGTERM)
    code = p.proc.wait(30)
    assert code == 128 + signal.SIGTERM, p.output()
    assert "exiting without a clean stop" in p.output()
    wait_until(lambda: alive.get("hung") is False, timeout=8, what="token gone after the forced exit")


def test_sigkill_token_disappears_within_the_lease(bus, launch, alive):
    p = launch(PROBE, "--time-mode", "realtime")
    wait_alive(bus, alive, "probe")
    p.kill()
    t0 = time.monotonic()
    wait_until(lambda: alive.get("probe") is False, timeout=8, what="token gone after SIGKILL")
    assert time.monotonic() - t0 < 8


def test_peer_to_peer_without_router(robot_name, tmp_path, collector):
    port = free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1", MOBMAN_ROBOT=robot_name, ZENOH_MODE="peer", ZENOH_LISTEN=f"tcp/127.0.0.1:{port}")
    env.pop("ZENOH_CONNECT", None)
    p = Process([sys.executable, "-m", PROBE, "--time-mode", "realtime"], env, tmp_path / "peer.log")
    try:
        with Bus(BusSettings(robot=robot_name, mode="peer", connect=[f"tcp/127.0.0.1:{port}"]), name="test") as bus:
            bus.subscribe("telemetry/probe/echo", collector)
            def roundtrip():
                bus.publish("sensor/odom", odom(0.42))
                return any(m.get("v_left") == pytest.approx(0.42) for m in collector.messages())
            wait_until(roundtrip, timeout=15, interval=0.1, what="peer-to-peer echo")
    finally:
        assert p.stop() == 0, p.output()
