"""`mobman monitor --once --json` and `mobman echo` against real publishers over a real router (and peer to peer)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from tests.conftest import ROOT, Process, free_port, wait_port, wait_until

pytestmark = pytest.mark.integration

PUBLISHER = "tests.monitoring.rate_publisher"


def true_rate(log_path, key: str) -> float:
    sent = json.loads(log_path.read_text())[key]
    return (len(sent) - 1) / (sent[-1] - sent[0])


def run_cli(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for var in ("MOBMAN_ROBOT", "ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        env.pop(var, None)
    return subprocess.run([sys.executable, "-m", "shared.cli", *argv], env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def wait_alive(bus, names: set[str], timeout: float = 20.0) -> None:
    alive: set[str] = set()
    bus.watch_liveliness("alive/*", lambda suffix, up: (alive.add if up else alive.discard)(suffix.split("/", 1)[1]))
    wait_until(lambda: names <= alive, timeout, what=f"liveliness of {sorted(names)}")


def test_monitor_once_json_rates_liveliness_health_topology(router, robot_name, bus, launch, tmp_path):
    rates = {"telemetry/pa/slow": 5.0, "telemetry/pa/fast": 50.0, "sensor/odom": 20.0}
    log_a, log_b = tmp_path / "a.json", tmp_path / "b.json"
    pa = launch(PUBLISHER, "--name", "pa", "--log", str(log_a), *[a for k in ("telemetry/pa/slow", "telemetry/pa/fast") for a in ("--key", f"{k}:{rates[k]}")])
    pb = launch(PUBLISHER, "--name", "pb", "--log", str(log_b), "--key", "sensor/odom:20")
    wait_alive(bus, {"pa", "pb"})
    time.sleep(1.0)  # steady state

    result = run_cli("monitor", f"mobman/{robot_name}/**", "--once", "--json", "--duration", "3", "--connect", router.endpoint)
    assert result.returncode == 0, result.stderr
    snap = json.loads(result.stdout)
    pa.stop()
    pb.stop()

    prefix = f"mobman/{robot_name}/"
    for suffix, log in (("telemetry/pa/slow", log_a), ("telemetry/pa/fast", log_a), ("sensor/odom", log_b)):
        entry = snap["keys"][prefix + suffix]
        truth = true_rate(log, suffix)
        assert truth == pytest.approx(rates[suffix], rel=0.05)  # the publisher keeps its schedule
        assert entry["rate_hz"] == pytest.approx(truth, rel=0.10), (suffix, entry)
        assert entry["bandwidth_Bps"] == pytest.approx(entry["rate_hz"] * entry["size_mean_B"], rel=1e-3)
        assert 0 < entry["size_mean_B"] < 1000
        assert entry["age_s"] < 3.0 / rates[suffix] + 0.5
    # who publishes: the bus's attachment, and the router's admin space (zid -> liveliness token -> name)
    assert snap["keys"][prefix + "sensor/odom"]["publishers"] == ["pb"]
    assert snap["keys"][prefix + "telemetry/pa/fast"]["publisher_services"] == ["pa"]
    assert len(snap["keys"][prefix + "telemetry/pa/fast"]["publisher_zids"]) == 1

    services = {s["service"]: s for s in snap["services"] if s["robot"] == robot_name}
    assert {"pa", "pb"} <= set(services)
    for name in ("pa", "pb"):
        assert services[name]["alive"] is True
        assert services[name]["health"]["service"] == name  # health/<service> decoded
        assert len(services[name]["zids"]) == 1
    # health/<service> itself is a public key with ~1 Hz
    assert snap["keys"][prefix + "health/pa"]["rate_hz"] == pytest.approx(1.0, rel=0.25)

    topo = snap["topology"]
    routers = [n for n in topo["nodes"] if n["whatami"] == "router"]
    assert len(routers) == 1 and router.endpoint in routers[0]["locators"]
    client_zids = {s["zid"] for s in routers[0]["sessions"] if s["whatami"] == "client"}
    assert services["pa"]["zids"][0] in client_zids and topo["local_zid"] in client_zids
    assert all(s["links"] for s in routers[0]["sessions"])
    assert snap["monitor"]["samples"] > 0 and snap["monitor"]["cpu_s"] >= 0.0


def test_monitor_sees_a_service_go_away(router, robot_name, bus, launch, tmp_path):
    p = launch(PUBLISHER, "--name", "gone", "--log", str(tmp_path / "g.json"), "--key", "telemetry/gone/x:20")
    wait_alive(bus, {"gone"})
    time.sleep(0.5)
    p.stop()
    time.sleep(0.5)
    result = run_cli("monitor", f"mobman/{robot_name}/**", "--once", "--json", "--duration", "1.5", "--connect", router.endpoint)
    assert result.returncode == 0, result.stderr
    snap = json.loads(result.stdout)
    assert not any(s["service"] == "gone" and s["alive"] for s in snap["services"])
    assert f"mobman/{robot_name}/telemetry/gone/x" not in snap["keys"]  # silent: nothing arrived in the window


def test_monitor_peer_to_peer_without_router(robot_name, tmp_path):
    """No router: the monitor connects straight to a peer that listens."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    env = dict(os.environ, PYTHONUNBUFFERED="1", MOBMAN_ROBOT=robot_name)
    for var in ("ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        env.pop(var, None)
    log = tmp_path / "p.json"
    pub = Process([sys.executable, "-m", PUBLISHER, "--name", "peerpub", "--log", str(log), "--listen", endpoint, "--key", "telemetry/peerpub/x:25"], env, tmp_path / "peer.log")
    try:
        wait_port(port)
        time.sleep(1.0)
        result = run_cli("monitor", f"mobman/{robot_name}/**", "--once", "--json", "--duration", "2.5", "--mode", "peer", "--connect", endpoint)
    finally:
        pub.stop()
    assert result.returncode == 0, result.stderr
    snap = json.loads(result.stdout)
    entry = snap["keys"][f"mobman/{robot_name}/telemetry/peerpub/x"]
    assert entry["rate_hz"] == pytest.approx(true_rate(log, "telemetry/peerpub/x"), rel=0.10)
    assert any(s["service"] == "peerpub" and s["alive"] for s in snap["services"])


def test_monitor_text_view_and_bad_keyexpr(router, robot_name, bus, launch, tmp_path):
    launch(PUBLISHER, "--name", "tv", "--log", str(tmp_path / "t.json"), "--key", "telemetry/tv/x:10")
    wait_alive(bus, {"tv"})
    result = run_cli("monitor", "--robot", robot_name, "telemetry/**", "--once", "--duration", "1.5", "--connect", router.endpoint)
    assert result.returncode == 0, result.stderr
    assert f"mobman/{robot_name}/telemetry/tv/x" in result.stdout
    assert "TOPOLOGY" in result.stdout and "router" in result.stdout
    bad = run_cli("monitor", "mobman/a**b", "--once", "--connect", router.endpoint)
    assert bad.returncode == 2 and "invalid key expression" in bad.stderr


def test_echo_prints_decoded_json_lines(router, robot_name, bus, launch, tmp_path):
    launch(PUBLISHER, "--name", "ec", "--log", str(tmp_path / "e.json"), "--key", "sensor/camera:5", "--key", "telemetry/ec/x:20")
    wait_alive(bus, {"ec"})
    cam = run_cli("echo", "sensor/camera", "--robot", robot_name, "--count", "2", "--timeout", "20", "--connect", router.endpoint)
    assert cam.returncode == 0, cam.stderr
    lines = [json.loads(line) for line in cam.stdout.splitlines()]
    assert len(lines) == 2
    msg = lines[0]["msg"]
    assert lines[0]["key"] == f"mobman/{robot_name}/sensor/camera" and lines[0]["from"] == "ec"
    assert msg["data"] == "<230400 bytes>" and msg["width"] == 320
    assert len(msg["K"]) == 9  # 9 values: short enough to print whole
    tel = run_cli("echo", f"mobman/{robot_name}/telemetry/**", "--count", "1", "--timeout", "20", "--connect", router.endpoint)
    values = json.loads(tel.stdout.splitlines()[0])["msg"]["values"]
    assert values[3] == "...34 more..." and len(values) == 7
    full = run_cli("echo", f"mobman/{robot_name}/telemetry/**", "--full", "--count", "1", "--timeout", "20", "--connect", router.endpoint)
    assert len(json.loads(full.stdout.splitlines()[0])["msg"]["values"]) == 40
