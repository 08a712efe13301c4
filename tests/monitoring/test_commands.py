"""The pure parts of the monitoring commands, and KeyMonitor fed by a real in-process Zenoh session."""

from __future__ import annotations

import base64
import json
import time

import msgpack
import pytest
import zenoh

from shared import codec
from shared.commands.echo import echo_line, shorten
from shared.commands.monitor import (
    KeyMonitor,
    attachment_name,
    liveliness_keyexpr,
    parse_admin,
    parse_alive_key,
    render_table,
    resolve_keyexpr,
    services_by_zid,
)
from shared.commands.record import dedupe_keyexprs
from shared.commands.replay import replay_schedule, rewrite_robot, schedule_offset
from shared.exceptions import SettingsError
from tests.conftest import wait_until

ROUTER = "bfc89c4dedac8cc38251743f7d7a0f1c"
SVC = "6df7856fae9628f63a0337d3bf6dca07"
MON = "29783212470b4f5752d9042e4e66cc19"

# Replies as zenoh 1.10's router admin space gives them (captured from a real router).
ADMIN_REPLIES = [
    (f"@/{ROUTER}/router/token/mobman/mm1/alive/svcA", json.dumps({"routers": [ROUTER], "peers": [], "clients": [SVC]}).encode()),
    (f"@/{ROUTER}/router/publisher/mobman/mm1/telemetry/x", json.dumps({"routers": [], "peers": [], "clients": [SVC]}).encode()),
    (f"@/{MON}/session/transport/unicast/{ROUTER}", json.dumps({"zid": ROUTER, "whatami": "router"}).encode()),
    (
        f"@/{ROUTER}/router",
        json.dumps(
            {
                "locators": ["tcp/127.0.0.1:17991"],
                "sessions": [
                    {"links": [{"dst": "tcp/127.0.0.1:54280", "src": "tcp/127.0.0.1:17991"}], "peer": MON, "whatami": "client"},
                    {"links": [{"dst": "tcp/127.0.0.1:54276", "src": "tcp/127.0.0.1:17991"}], "peer": SVC, "whatami": "client"},
                ],
                "version": "v1.10.2-cc83980 built with rustc 1.97.1",
                "zid": ROUTER,
            }
        ).encode(),
    ),
    (f"@/{ROUTER}/router/subscriber/mobman/**", json.dumps({"routers": [ROUTER], "peers": [], "clients": [MON]}).encode()),
    (f"@/{ROUTER}/router/linkstate/north", b'graph {\n    0 [ label = "bfc8" ]\n}\n'),
    (f"@/{ROUTER}/router/metrics", b"\x1f\x8b\x08\x00garbage-gzip"),
    (f"@/{ROUTER}/router/config", b"not json"),
]


def test_parse_admin_builds_topology():
    topo = parse_admin(ADMIN_REPLIES)
    assert topo["replies"] == len(ADMIN_REPLIES)
    (node,) = topo["nodes"]
    assert node["zid"] == ROUTER and node["whatami"] == "router" and node["version"] == "v1.10.2-cc83980"
    assert node["locators"] == ["tcp/127.0.0.1:17991"]
    assert {s["zid"] for s in node["sessions"]} == {MON, SVC}
    assert node["sessions"][0]["links"] == ["tcp/127.0.0.1:17991 -> tcp/127.0.0.1:54280"]
    assert topo["tokens"] == {"mobman/mm1/alive/svcA": [SVC]}  # clients, not the router that relays it
    assert topo["publishers"] == {"mobman/mm1/telemetry/x": [SVC]}
    assert topo["subscribers"] == {"mobman/**": [MON]}
    assert list(topo["linkstate"]) == [f"{ROUTER}/north"]
    assert topo["unparsed"] == [f"@/{ROUTER}/router/config"]
    assert services_by_zid(topo) == {SVC: ["svcA"]}


def test_parse_admin_ignores_foreign_keys():
    topo = parse_admin([("mobman/x", b"{}"), ("@/short", b"{}")])
    assert topo["nodes"] == [] and topo["replies"] == 2


@pytest.mark.parametrize(
    "expr, robot, expected",
    [
        ("sensor/odom", "mm1", "mobman/mm1/sensor/odom"),
        ("mobman/**", "mm1", "mobman/**"),
        ("mobman/*/state/pose", "mm2", "mobman/*/state/pose"),
        ("@/**", "mm1", "@/**"),
        ("telemetry/**", "r7", "mobman/r7/telemetry/**"),
    ],
)
def test_resolve_keyexpr(expr, robot, expected):
    assert resolve_keyexpr(expr, robot) == expected


def test_resolve_keyexpr_refuses_invalid():
    with pytest.raises(SettingsError, match="invalid key expression"):
        resolve_keyexpr("mobman/a**b", "mm1")


def test_small_parsers():
    assert attachment_name(b"sim") == "sim"
    assert attachment_name(b"coordinator@0123abcd") == "coordinator"
    assert attachment_name(b"\xff\xfe") is None and attachment_name(None) is None and attachment_name(b"\x00x") is None
    assert parse_alive_key("mobman/mm1/alive/sim") == ("mm1", "sim")
    assert parse_alive_key("mobman/mm1/health/sim") is None
    assert liveliness_keyexpr("mobman/mm1/**") == "mobman/mm1/alive/*"
    assert liveliness_keyexpr("mobman/**") == "mobman/*/alive/*"
    assert liveliness_keyexpr("@/**") == "mobman/*/alive/*"


def test_shorten_and_echo_line():
    msg = {"ranges": list(range(361)), "cov": [0.0] * 9, "data": b"\x00" * 100, "bad": float("nan"), "nested": {"q": [1.0] * 20}}
    out = shorten(msg)
    assert out["ranges"] == [0, 1, 2, "...355 more...", 358, 359, 360]
    assert out["cov"] == [0.0] * 9
    assert out["data"] == "<100 bytes>" and out["bad"] == "nan"
    assert len(out["nested"]["q"]) == 7
    full = shorten(msg, full=True)
    assert len(full["ranges"]) == 361 and base64.b64decode(full["data"]) == b"\x00" * 100
    line, ok = echo_line("mobman/mm1/sensor/scan", codec.encode({"ranges": [1.0] * 3}), b"sim")
    assert ok and json.loads(line) == {"key": "mobman/mm1/sensor/scan", "from": "sim", "size": len(codec.encode({"ranges": [1.0] * 3})), "msg": {"ranges": [1.0] * 3}}
    line, ok = echo_line("k", b"\xc1", None)
    assert not ok and "undecodable" in json.loads(line)["error"]


def test_rewrite_robot_and_schedule():
    assert rewrite_robot("mobman/mm1/sensor/odom", "mm9") == "mobman/mm9/sensor/odom"
    assert rewrite_robot("mobman/mm1/sensor/odom", None) == "mobman/mm1/sensor/odom"
    assert rewrite_robot("other/key", "mm9") == "other/key"
    times = [1_000_000_000, 1_500_000_000, 1_499_999_000, 3_000_000_000]
    assert replay_schedule(times, 1.0) == [0.0, 0.5, 0.5, 2.0]  # never backwards
    assert replay_schedule(times, 2.0) == [0.0, 0.25, 0.25, 1.0]
    assert replay_schedule(times, 0.0) == [0.0] * 4
    assert schedule_offset(0, 10**9, 4.0) == 0.25


def test_dedupe_keyexprs():
    assert dedupe_keyexprs(["mobman/mm1/**", "mobman/**"]) == ["mobman/**"]
    assert dedupe_keyexprs(["mobman/**", "mobman/mm1/sensor/odom", "mobman/**"]) == ["mobman/**"]
    assert dedupe_keyexprs(["mobman/a/*", "mobman/*/x"]) == ["mobman/a/*", "mobman/*/x"]  # partial overlap: both kept


def test_key_monitor_over_a_real_local_session():
    """One in-process zenoh session (no network): samples, attachments, health and liveliness reach the snapshot."""
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    mon = KeyMonitor(window_s=5.0)
    with zenoh.open(conf) as session:
        session.declare_subscriber("mobman/**", mon.on_sample)
        session.liveliness().declare_subscriber("mobman/*/alive/*", mon.on_alive, history=True)
        token = session.liveliness().declare_token("mobman/mm1/alive/sim")
        for i in range(21):
            session.put("mobman/mm1/sensor/odom", msgpack.packb({"i": i}), attachment=b"sim")
            time.sleep(0.01)
        session.put("mobman/mm1/health/sim", codec.encode({"service": "sim", "loop_rate_hz": 20.0, "drops": {"wrong_type": 2}}), attachment=b"sim")
        session.put("mobman/mm1/health/bad", b"\xc1", attachment=b"bad")
        wait_until(lambda: len(mon._pending) >= 24, 5, what="callbacks")
        snap = mon.snapshot(parse_admin(ADMIN_REPLIES))
        token.undeclare()
        wait_until(lambda: mon.drain() or mon.alive.get("mobman/mm1/alive/sim") is False, 5, what="token gone")
    odom = snap["keys"]["mobman/mm1/sensor/odom"]
    assert odom["total"] == 21 and odom["publishers"] == ["sim"]
    assert 20.0 < odom["rate_hz"] < 110.0, (odom, mon.windows["mobman/mm1/sensor/odom"]._times)  # 10 ms sleeps: at most 100 Hz, at least 20 Hz on a loaded machine
    services = {s["service"]: s for s in snap["services"]}
    assert services["sim"]["alive"] is True and services["sim"]["health"]["loop_rate_hz"] == 20.0
    assert "mobman/mm1/health/bad" in mon.health_errors
    text = render_table(snap)
    assert "mobman/mm1/sensor/odom" in text and "mm1/sim" in text and "wrong_type=2" in text
    assert f"router {ROUTER}" in text


def test_connection_settings_default_to_a_client_of_the_run_endpoint():
    import argparse

    from shared.bus import DEFAULT_ENDPOINT
    from shared.commands.monitor import add_connection_arguments, connection_settings

    parser = argparse.ArgumentParser()
    add_connection_arguments(parser)
    s = connection_settings(parser.parse_args([]), env={})
    assert s.mode == "client" and s.connect == [DEFAULT_ENDPOINT] and s.robot == "mm1"
    s = connection_settings(parser.parse_args(["--mode", "peer", "--connect", "tcp/127.0.0.1:1234", "--robot", "r2"]), env={})
    assert s.mode == "peer" and s.connect == ["tcp/127.0.0.1:1234"] and s.robot == "r2"
    s = connection_settings(parser.parse_args([]), env={"ZENOH_MODE": "peer", "ZENOH_CONNECT": "tcp/127.0.0.1:9", "MOBMAN_ROBOT": "r3"})
    assert s.mode == "peer" and s.connect == ["tcp/127.0.0.1:9"] and s.robot == "r3"
    with pytest.raises(SettingsError):
        connection_settings(parser.parse_args(["--robot", "a/b"]), env={})
