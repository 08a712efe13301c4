"""The localization service with the simulator, over real Zenoh sessions on loopback (lockstep)."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from shared.robot import WHEEL_DIAMETER, WHEELBASE
from tests.conftest import wait_until

pytestmark = pytest.mark.integration

TICKS = 120


class TickLog:
    """Latest clock tick and messages by tick; the callbacks only store."""

    def __init__(self):
        self.lock = threading.Lock()
        self.clock_tick = -1
        self.pose: dict[int, dict] = {}
        self.truth: dict[int, dict] = {}
        self.health: dict = {}

    def on_clock(self, _key, msg):
        with self.lock:
            self.clock_tick = max(self.clock_tick, msg["tick"])

    def on_pose(self, _key, msg):
        with self.lock:
            self.pose[msg["tick"]] = msg

    def on_truth(self, _key, msg):
        with self.lock:
            self.truth[msg["tick"]] = msg

    def on_health(self, _key, msg):
        with self.lock:
            self.health = msg


def wheel_command(v: float, omega: float) -> dict:
    """Eq. 9–12: wheel revolutions per second for speed v (m/s) and turn rate omega (rad/s)."""
    delta = omega * WHEELBASE / (WHEEL_DIAMETER * math.pi)
    base = v / (math.pi * WHEEL_DIAMETER)
    return {"u_left": base - delta / 2.0, "u_right": base + delta / 2.0}


def test_tracks_the_simulated_platform(bus, launch):
    log = TickLog()
    bus.subscribe("clock", log.on_clock)
    bus.subscribe("state/pose", log.on_pose)
    bus.subscribe("truth/state", log.on_truth)
    bus.subscribe("health/localization", log.on_health)
    loc = launch("services.localization", "--time-mode", "lockstep", "--initial-std", "0.05,0.05,2", "--lockstep-timeout", "10")
    sim = launch("sim", "--time-mode", "lockstep", "--max-ticks", str(TICKS), "--camera-every", "0",
                 "--command-timeout", "1.0", "--wait-for", "localization")
    # Play the controllers: drive forward while turning gently, one command set per tick.
    sent = -1
    deadline = time.monotonic() + 120.0
    while sent < TICKS - 1 and time.monotonic() < deadline:
        with log.lock:
            tick = log.clock_tick
        if tick > sent:
            stamp = tick * 0.05
            bus.publish("cmd/wheels", wheel_command(0.4, 0.3), stamp=stamp, tick=tick)
            bus.publish("cmd/arm", {"qd": np.zeros(7)}, stamp=stamp, tick=tick)
            bus.publish("cmd/gripper", {"close": False}, stamp=stamp, tick=tick)
            sent = tick
        else:
            time.sleep(0.002)
        assert sim.proc.poll() is None or sent >= TICKS - 1, sim.output()[-2000:]
    wait_until(lambda: len(log.pose) >= TICKS - 5, timeout=30, what="state/pose for the run's ticks")
    wait_until(lambda: "tracking" in log.health, timeout=5, what="health/localization")
    assert loc.proc.poll() is None, loc.output()[-2000:]

    with log.lock:
        ticks = sorted(set(log.pose) & set(log.truth))
        errors = []
        for t in ticks:
            p, tr = log.pose[t], log.truth[t]
            errors.append([p["x"] - tr["x"], p["y"] - tr["y"], math.remainder(p["theta"] - tr["theta"], 2 * math.pi)])
            assert p["cov"].shape == (3, 3)
        last = log.pose[ticks[-1]]
        health = dict(log.health)
    errors = np.array(errors)
    assert len(ticks) >= TICKS - 5
    moved = math.hypot(log.truth[ticks[-1]]["x"] - log.truth[ticks[0]]["x"], log.truth[ticks[-1]]["y"] - log.truth[ticks[0]]["y"])
    assert moved > 1.0  # the platform really drove
    pos = np.hypot(errors[:, 0], errors[:, 1])
    assert pos.max() < 0.05, pos
    assert np.abs(errors[:, 2]).max() < math.radians(1.5)
    assert last["tracking"] is True and last["lines_matched"] >= 2
    assert health["tracking"] is True


def test_lost_track_shows_on_pose_and_health_and_garbage_is_dropped(bus, launch):
    """Test-side producer: good scans, then blind ones (all no-returns) → tracking false; a malformed
    scan in between is dropped by the runtime, and the service keeps stepping."""
    from sim import sensors
    from sim.world import World
    from shared.scenario import DEFAULT_SCENARIO, load_scenario

    log = TickLog()
    bus.subscribe("state/pose", log.on_pose)
    bus.subscribe("health/localization", log.on_health)
    alive = {}
    bus.watch_liveliness("alive/*", lambda suffix, up: alive.__setitem__(suffix.split("/", 1)[1], up))
    # a long lockstep timeout: under load the service must wait for every scan, not step without it
    loc = launch("services.localization", "--time-mode", "lockstep", "--lost-after-scans", "5", "--lockstep-timeout", "10")
    wait_until(lambda: alive.get("localization"), timeout=20, what="alive/localization")
    world = World.from_scenario(load_scenario(DEFAULT_SCENARIO), np.random.default_rng(0))
    laser = sensors.LaserConfig()
    good = sensors.scan_message(world, laser, np.random.default_rng(1))
    blind = dict(good, ranges=np.full(laser.beams, laser.range_max))
    odom = sensors.odom_message(world)
    for tick in range(20):
        stamp = tick * 0.05
        bus.publish("clock", {"tick": tick, "dt": 0.05, "mode": "lockstep"}, stamp=stamp, tick=tick)
        bus.publish("sensor/odom", odom, stamp=stamp, tick=tick)
        if tick == 3:
            bus.publish_bytes("sensor/scan", b"\x93\x01\x02\x03")  # a msgpack list, not a map
        bus.publish("sensor/scan", good if tick < 5 else blind, stamp=stamp, tick=tick)
        wait_until(lambda: tick in log.pose, timeout=10, what=f"state/pose of tick {tick}")
    with log.lock:
        tracking = [log.pose[t]["tracking"] for t in range(20)]
        matched = [log.pose[t]["lines_matched"] for t in range(20)]
    # not trusted until the start pose is confirmed (5 scans with a matched line, then the map check),
    # tracking until 5 blind scans, then lost (relocalizing on no returns is impossible)
    assert not any(tracking[:4]) and all(tracking[4:9]) and not any(tracking[9:]), tracking
    assert min(matched[:5]) >= 2 and max(matched[5:]) == 0
    wait_until(lambda: log.health.get("tracking") is False, timeout=5, what="health/localization tracking false")
    assert log.health["drops"].get("undecodable", 0) >= 1
    assert loc.proc.poll() is None


def test_realtime_mode_on_latest_inputs(bus, launch):
    """No clock: the service runs at its rate on the latest odom and scan, with no tick."""
    from sim import sensors
    from sim.world import World
    from shared.scenario import DEFAULT_SCENARIO, load_scenario

    poses = []
    bus.subscribe("state/pose", lambda _k, m: poses.append(m))
    alive = {}
    bus.watch_liveliness("alive/*", lambda suffix, up: alive.__setitem__(suffix.split("/", 1)[1], up))
    launch("services.localization", "--time-mode", "realtime", "--rate", "20")
    wait_until(lambda: alive.get("localization"), timeout=20, what="alive/localization")
    world = World.from_scenario(load_scenario(DEFAULT_SCENARIO), np.random.default_rng(0))
    laser, rng = sensors.LaserConfig(), np.random.default_rng(1)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        now = time.monotonic() - t0
        bus.publish("sensor/odom", sensors.odom_message(world), stamp=now)
        bus.publish("sensor/scan", sensors.scan_message(world, laser, rng), stamp=now)
        time.sleep(0.05)
    wait_until(lambda: len(poses) >= 10, timeout=5, what="state/pose in realtime")
    last = poses[-1]
    assert last["tick"] is None and last["tracking"] is True
    # a step that finds no new scan (the producer is slower than the loop under load) predicts only
    assert max(p["lines_matched"] for p in poses[-10:]) >= 2
    assert math.hypot(last["x"] - 1.0, last["y"] - 3.0) < 0.02
