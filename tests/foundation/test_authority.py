"""Command authority (shared/authority.py) on the in-memory transport: who is heard on which key."""

from __future__ import annotations

import time

from shared import authority, keys
from shared.bus import Bus, BusSettings
from shared.transport import MemoryHub
from tests.conftest import Collector


def _bus(hub: MemoryHub, name: str) -> Bus:
    return Bus(BusSettings(robot="r"), name=name, transport=hub.transport()).open()


WHEELS = {"u_left": 0.1, "u_right": 0.1}


def test_rightful_publishers_from_the_table():
    assert authority.rightful(keys.CMD_WHEELS) == ("platform_control",)
    assert authority.rightful(keys.ODOM) == ("sim", "segway_rmp")
    assert authority.rightful("health/perception") == ("perception",)
    assert authority.rightful("telemetry/arm_control/tool") == ("arm_control",)
    assert authority.rightful("coord/anything") == ("coordinator",)
    assert authority.rightful("cmd/unknown") == ()
    assert authority.rightful("srv/sim/state") is None


def test_only_the_session_holding_the_token_is_heard_and_a_stranger_is_counted():
    hub = MemoryHub()
    sim, pc, stranger = _bus(hub, "sim"), _bus(hub, "platform_control"), _bus(hub, "stranger")
    got = Collector()
    sim.subscribe(keys.CMD_WHEELS, got)
    stranger.publish(keys.CMD_WHEELS, WHEELS)  # unclaimed (no platform_control yet): heard
    pc.declare_authority("platform_control")
    pc.publish(keys.CMD_WHEELS, WHEELS)
    stranger.publish(keys.CMD_WHEELS, {"u_left": 1.0, "u_right": 1.0})
    assert [m["src"] for m in got.messages()] == [stranger.zid, pc.zid]
    assert sim.authority.unauthorised[keys.CMD_WHEELS] == 0  # the stranger waits for a token it never gets ...
    time.sleep(authority.GRACE_S + 0.05)
    pc.publish(keys.CMD_WHEELS, WHEELS)  # ... and is judged once the grace is over
    assert sim.authority.unauthorised[keys.CMD_WHEELS] == 1
    assert sim.drops.snapshot()[authority.UNAUTHORISED] == 1
    assert len(got.messages()) == 3


def test_a_newcomers_first_message_waits_for_its_token():
    hub = MemoryHub()
    sim, pc = _bus(hub, "sim"), _bus(hub, "platform_control")
    got = Collector()
    sim.subscribe(keys.CMD_WHEELS, got)
    old = _bus(hub, "platform_control")
    old.declare_authority("platform_control")
    old.close()  # claimed, and its holder gone
    time.sleep(authority.GRACE_S + 0.05)
    pc.publish(keys.CMD_WHEELS, WHEELS)  # before its token: held back
    assert got.messages() == []
    pc.declare_authority("platform_control")  # the token comes: the message is heard
    assert [m["src"] for m in got.messages()] == [pc.zid]
    assert sim.authority.unauthorised[keys.CMD_WHEELS] == 0


def test_a_second_session_of_a_commander_is_a_conflict_and_not_heard():
    hub = MemoryHub()
    sim, first, second = _bus(hub, "sim"), _bus(hub, "pc1"), _bus(hub, "pc2")
    got = Collector()
    sim.subscribe(keys.CMD_WHEELS, got)
    first.declare_authority("platform_control")
    second.declare_authority("platform_control")
    assert sim.authority.conflicts() == {"platform_control"}
    second.publish(keys.CMD_WHEELS, WHEELS)
    first.publish(keys.CMD_WHEELS, WHEELS)
    assert [m["src"] for m in got.messages()] == [first.zid]
    assert sim.authority.unauthorised[keys.CMD_WHEELS] == 1
    first.close()  # the first one goes: the second is the holder now
    assert sim.authority.holder("platform_control") == second.zid and not sim.authority.conflicts()
