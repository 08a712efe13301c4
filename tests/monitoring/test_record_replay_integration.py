"""`mobman record` and `mobman replay` over a real router: lossless recording, exact replay, damaged files."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections import defaultdict

import msgpack
import pytest

from shared.recording import read_recording
from tests.conftest import Process, wait_until
from tests.monitoring.test_monitor_integration import PUBLISHER, run_cli, wait_alive

pytestmark = pytest.mark.integration


def cli_env() -> dict:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for var in ("MOBMAN_ROBOT", "ZENOH_MODE", "ZENOH_CONNECT", "ZENOH_CONFIG", "ZENOH_LISTEN"):
        env.pop(var, None)
    return env


def start_recorder(router, out, keyexpr: str, tmp_path, tag: str) -> Process:
    rec = Process(
        [sys.executable, "-m", "shared.cli", "record", "-o", str(out), keyexpr, "--connect", router.endpoint],
        cli_env(),
        tmp_path / f"record-{tag}.log",
    )
    wait_until(lambda: "recording" in rec.output(), 20, what="recorder start-up line")
    time.sleep(0.5)  # the subscription reaches the router
    return rec


def stop_recorder(rec: Process) -> str:
    rec.proc.send_signal(signal.SIGINT)
    rc = rec.proc.wait(30)
    out = rec.output()
    assert rc == 0, out
    return out


def by_key(messages, rename=lambda k: k) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    for m in messages:
        out[rename(m.key)].append(m.data)
    return dict(out)


def test_record_then_replay_reproduces_every_payload(router, robot_name, bus, launch, tmp_path):
    launch(PUBLISHER, "--name", "rp", "--log", str(tmp_path / "rp.json"),
           "--key", "sensor/odom:50", "--key", "telemetry/rp/x:20", "--key", "sensor/camera:5")
    wait_alive(bus, {"rp"})
    a_path = tmp_path / "a.mcap"
    rec_a = start_recorder(router, a_path, f"mobman/{robot_name}/**", tmp_path, "a")
    time.sleep(2.5)
    summary = stop_recorder(rec_a)
    assert "dropped 0" in summary

    a = read_recording(a_path)
    assert a.complete and a.damage is None  # Ctrl-C closed the file properly
    a_keys = by_key(a.messages)
    prefix = f"mobman/{robot_name}/"
    assert {prefix + "sensor/odom", prefix + "telemetry/rp/x", prefix + "sensor/camera"} <= set(a_keys)
    assert len(a_keys[prefix + "sensor/odom"]) > 60
    assert len(a_keys[prefix + "sensor/camera"][0]) > 230_000
    # publish time comes from the message stamp (the bus stamps wall time here)
    odom = [m for m in a.messages if m.key == prefix + "sensor/odom"]
    assert odom[0].publish_time_ns == pytest.approx(msgpack.unpackb(odom[0].data)["stamp"] * 1e9, abs=1e3)
    assert abs(odom[0].publish_time_ns - odom[0].log_time_ns) < 2e9

    # "fast": 4x real time. (--rate 0, no waiting at all, has lost camera-sized messages under heavy
    # machine load in this test; see docs/monitoring.md, "Known limitations".)
    for new, rate in (("replay" + robot_name, "1"), ("fast" + robot_name, "4")):
        b_path = tmp_path / f"b-{new}.mcap"
        rec_b = start_recorder(router, b_path, f"mobman/{new}/**", tmp_path, new)
        result = run_cli("replay", str(a_path), "--robot", new, "--rate", rate, "--connect", router.endpoint)
        assert result.returncode == 0, result.stderr
        assert f"sent {len(a.messages)} messages" in result.stderr
        time.sleep(0.5)
        stop_recorder(rec_b)
        b = read_recording(b_path)
        assert b.complete
        renamed = by_key(b.messages, rename=lambda k: k.replace(f"mobman/{new}/", prefix, 1))
        assert {k: len(v) for k, v in renamed.items()} == {k: len(v) for k, v in a_keys.items()}, (rate, rec_b.output())
        assert renamed == a_keys  # key by key, payload by payload, in order
        span_a = (a.messages[-1].log_time_ns - a.messages[0].log_time_ns) / 1e9
        span_b = (b.messages[-1].log_time_ns - b.messages[0].log_time_ns) / 1e9
        if rate == "1":
            assert span_b == pytest.approx(span_a, rel=0.15)  # original timing
        else:
            assert span_b == pytest.approx(span_a / 4, rel=0.5) and span_b < span_a / 2


def test_recorder_loses_nothing_in_a_burst(router, robot_name, bus, launch, tmp_path, collector):
    """Publishers send as fast as the bus takes them (BLOCK congestion): the recorder keeps every message."""
    n_odom, n_cam = 4000, 60
    out = tmp_path / "burst.mcap"
    rec = start_recorder(router, out, f"mobman/{robot_name}/sensor/**", tmp_path, "burst")
    bus.subscribe("sensor/odom", collector)
    launch(PUBLISHER, "--name", "bo", "--log", str(tmp_path / "bo.json"), "--burst", str(n_odom), "--key", "sensor/odom:0")
    launch(PUBLISHER, "--name", "bc", "--log", str(tmp_path / "bc.json"), "--burst", str(n_cam), "--key", "sensor/camera:0")
    wait_until(lambda: len(collector.messages("sensor/odom")) >= n_odom, 120, what="the burst to pass")
    time.sleep(1.0)
    summary = stop_recorder(rec)
    assert "dropped 0" in summary
    contents = read_recording(out)
    assert contents.complete
    odom = [msgpack.unpackb(m.data)["seq"] for m in contents.messages if m.key.endswith("/sensor/odom")]
    cams = [m for m in contents.messages if m.key.endswith("/sensor/camera")]
    assert odom == list(range(n_odom))
    assert [msgpack.unpackb(m.data)["seq"] for m in cams] == list(range(n_cam))


def test_damaged_recordings_are_reported_not_fatal(router, robot_name, bus, launch, tmp_path):
    launch(PUBLISHER, "--name", "dm", "--log", str(tmp_path / "dm.json"), "--key", "sensor/camera:20", "--key", "sensor/odom:50")
    wait_alive(bus, {"dm"})
    path = tmp_path / "killed.mcap"
    rec = start_recorder(router, path, f"mobman/{robot_name}/**", tmp_path, "killed")
    time.sleep(2.0)
    rec.kill()  # SIGKILL: no footer, the last chunk is lost
    killed = read_recording(path)
    assert not killed.complete and killed.damage is not None
    assert len(killed.messages) > 20  # everything flushed before the kill

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    expected = read_recording(cut)
    assert expected.damage is not None and 0 < len(expected.messages) < len(killed.messages)
    new = "dmg" + robot_name
    b_path = tmp_path / "b.mcap"
    rec_b = start_recorder(router, b_path, f"mobman/{new}/**", tmp_path, "b")
    result = run_cli("replay", str(cut), "--robot", new, "--rate", "4", "--connect", router.endpoint)
    time.sleep(0.5)
    stop_recorder(rec_b)
    assert result.returncode == 0, result.stderr
    assert f"damaged after {len(expected.messages)} messages" in result.stderr
    assert len(read_recording(b_path).messages) == len(expected.messages)

    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(os.urandom(4096))
    bad = run_cli("replay", str(garbage), "--connect", router.endpoint)
    assert bad.returncode == 2 and "not an MCAP file" in bad.stderr
