"""The run-time interface over real Zenoh: every controller, in this process, each on its own session
through a router; list / get / set / dump round trips, refusals, events, the CLI's exit codes.

The services run in realtime without a simulator (their inputs stale: they ramp to a stop and keep
stepping), so a set applies at their next step.
"""

from __future__ import annotations

import sys
import threading
import time
import tomllib
from contextlib import ExitStack

import pytest

from shared import keys, processes
from shared.cli import main as cli_main
from shared.param_client import ServiceQueryError, dump_toml, get_param, list_params, set_params, state
from shared.runtime import Node, configure_from_settings, parse_settings
from tests.conftest import Collector, Router, wait_until
from tests.params.param_doc import service_class

pytestmark = pytest.mark.integration


class Running:
    """A service on its own node and thread (what main_for does, without signals)."""

    def __init__(self, name: str, router: Router, robot: str, cls=None, extra: tuple[str, ...] = ()):
        cls = cls or service_class(name)
        settings = parse_settings(cls, ["--time-mode", "realtime", "--robot", robot, "--mode", "client",
                                        "--connect", router.endpoint, *extra], env={})
        self.service = configure_from_settings(cls, settings)
        self.node = Node(settings, health_extra=self.service.health_extra, install_signals=False, announce=False)
        self.thread = threading.Thread(target=self.service.run, args=(self.node,), daemon=True)

    def __enter__(self):
        self.node.__enter__()
        self.service.activate(self.node)
        self.node.announce()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.node.stopping.set()
        self.thread.join(timeout=5.0)
        self.service.deactivate()
        self.node.__exit__(*exc)


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    """A router, the five controllers and a client bus, with a collector on every params/events."""
    from shared.bus import Bus, BusSettings

    router = Router(tmp_path_factory.mktemp("router"))
    robot = "tparams"
    events = Collector()
    with ExitStack() as stack:
        stack.callback(router.stop)
        running = {n: stack.enter_context(Running(n, router, robot)) for n in processes.CONTROLLERS}
        bus = stack.enter_context(Bus(BusSettings(robot=robot, mode="client", connect=[router.endpoint]), name="tester"))
        bus.subscribe(keys.SRV_PARAM_EVENTS_ALL, events)
        wait_until(lambda: len(_answering(bus)) == len(processes.CONTROLLERS), timeout=30, what="every service answers")
        yield bus, running, events, router


def _answering(bus):
    try:
        return list_params(bus, None, timeout=1.0)
    except ServiceQueryError:
        return []


def values_of(bus, service):
    return {p["name"]: p["value"] for p in list_params(bus, service)[0]["params"]}


def another_value(p):
    if p["type"] == "bool":
        return not p["value"]
    if p["type"] == "int":
        return p["value"] + 1 if p["value"] < p["max"] else p["value"] - 1
    return (p["value"] + p["max"]) / 2 if p["value"] < p["max"] else (p["value"] + p["min"]) / 2


@pytest.mark.parametrize("service", processes.CONTROLLERS)
def test_list_get_set_dump_round_trip(system, service):
    bus, running, events, _ = system
    listed = list_params(bus, service)[0]
    declared = running[service].service.service_interface().params.params
    assert [p["name"] for p in listed["params"]] == list(declared)
    first = listed["params"][0]
    assert get_param(bus, service, first["name"]) == first
    assert {"name", "type", "unit", "default", "value", "description"} <= set(first)
    # set two at once: both apply together, at one tick, with one event
    a, b = listed["params"][0], listed["params"][-1]
    new = {a["name"]: another_value(a), b["name"]: another_value(b)}
    reply = set_params(bus, service, new, who="round-trip")
    assert reply["accepted"] == new
    wait_until(lambda: all(values_of(bus, service)[n] == v for n, v in new.items()), timeout=10, what="applied")
    event = wait_until(lambda: next((m for m in events.messages(keys.srv_param_events(service))
                                     if m["who"] == "round-trip"), None), timeout=5, what="event")
    assert event["changes"] == {n: {"old": p["value"], "new": new[n]} for n, p in ((a["name"], a), (b["name"], b))}
    # dump, change back to the defaults, then load the dump: the values of the dump come back
    dump = tomllib.loads(dump_toml(list_params(bus, service)[0]))[service]
    assert dump == values_of(bus, service)
    defaults = {p["name"]: p["default"] for p in listed["params"]}
    set_params(bus, service, defaults, who="reset")
    wait_until(lambda: values_of(bus, service) == defaults, timeout=10, what="defaults back")
    set_params(bus, service, dump, who="load")
    wait_until(lambda: values_of(bus, service) == dump, timeout=10, what="dump back")
    set_params(bus, service, defaults, who="reset")
    wait_until(lambda: values_of(bus, service) == defaults, timeout=10, what="defaults back")
    assert state(bus, service)["service"] == service


REFUSALS = [
    ("platform_control", {"tau": "fast"}, "wrong_type"),
    ("platform_control", {"v_max": 1.5}, "out_of_range"),  # above the hard bound robot.V_MAX
    ("platform_control", {"safety_distance": 0.05}, "out_of_range"),  # below D_s's hard bound
    ("platform_control", {"no_such": 1.0}, "unknown"),
    ("platform_control", {"rho_0_suppress": 0.5}, "rule"),  # Eq. 20's threshold inside Eq. 19's
    ("platform_control", {"tau": 0.3, "r_limit": 0.5}, "out_of_range"),  # one bad value: nothing applies
    ("coordinator", {"d_threshold_manip": 0.08}, "rule"),  # Eq. 5: must exceed d_threshold_mobile (0.10)
    ("coordinator", {"tau": [0.1]}, "wrong_type"),
    ("arm_control", {"nu_max": 2.0}, "out_of_range"),
    ("localization", {"lost_after_scans": 2.5}, "wrong_type"),
    ("perception", {"gain_lateral": True}, "wrong_type"),
]


@pytest.mark.parametrize("service, values, reason", REFUSALS)
def test_a_refused_set_says_why_and_changes_nothing(system, service, values, reason):
    bus, running, events, _ = system
    before = values_of(bus, service)
    n_events = len(events.messages())
    with pytest.raises(ServiceQueryError) as err:
        set_params(bus, service, values, who="refused")
    assert err.value.reason == reason
    assert any(name in str(err.value) for name in values) or reason == "rule"
    assert running[service].service.service_interface().params.pending() == []  # nothing queued to apply later
    assert values_of(bus, service) == before and len(events.messages()) == n_events


def test_the_cli_sets_and_says_why_it_refuses_in_one_line(system, capsys):
    bus, _, _, router = system
    conn = ["--connect", router.endpoint, "--robot", "tparams"]
    assert cli_main(["param", "set", "platform_control", "v_max=1.5", *conn]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "hard bound" in err
    for bad in (["param", "set", "platform_control", "v_max"], ["param", "get", "nosuch", "x"],
                ["param", "set", "platform_control", "tau=abc"]):
        assert cli_main([*bad, *conn]) == 2
        err = capsys.readouterr().err.strip()
        assert err and err.count("\n") == 0
    assert cli_main(["param", "set", "platform_control", "stop_margin=0.1", "tau=0.12", *conn]) == 0
    assert "accepted stop_margin=0.1, tau=0.12" in capsys.readouterr().out
    wait_until(lambda: values_of(bus, "platform_control")["tau"] == 0.12, timeout=10, what="applied")
    assert cli_main(["param", "get", "platform_control", "tau", *conn]) == 0
    assert capsys.readouterr().out.startswith("tau = 0.12 s (default 0.1)")
    assert cli_main(["param", "dump", "platform_control", *conn]) == 0
    assert tomllib.loads(capsys.readouterr().out)["platform_control"]["stop_margin"] == 0.1
    assert cli_main(["state", "localization", *conn]) == 0
    assert '"theta"' in capsys.readouterr().out
    assert cli_main(["state", "nosuch", *conn]) == 2 and capsys.readouterr().err.strip().count("\n") == 0
    assert cli_main(["param", "list", *conn]) == 0
    listing = capsys.readouterr().out
    assert all(f"{name} (tick " in listing for name in processes.CONTROLLERS)
    set_params(bus, "platform_control", {"stop_margin": 0.05, "tau": 0.1}, who="reset")


def test_an_applied_change_is_in_a_recording(system, tmp_path):
    """`mobman record` (as `mobman run --record` starts it, with srv/*/params/events among its keys)."""
    from shared import codec
    from shared.recording import read_recording
    from tests.conftest import Process
    from tests.monitoring.test_record_replay_integration import cli_env, stop_recorder

    bus, _, _, router = system
    path = tmp_path / "changes.mcap"
    rec = Process([sys.executable, "-m", "shared.cli", "record", "-o", str(path), "--quiet",
                   f"mobman/tparams/{keys.SRV_PARAM_EVENTS_ALL}", "--connect", router.endpoint], cli_env(),
                  tmp_path / "record.log")
    try:
        wait_until(lambda: path.exists(), 30, what="the recording file")
        time.sleep(1.0)  # the subscription reaches the router
        set_params(bus, "coordinator", {"epsilon_q": 0.2}, who="recorded")
        wait_until(lambda: values_of(bus, "coordinator")["epsilon_q"] == 0.2, timeout=10, what="applied")
        time.sleep(0.5)
    finally:
        stop_recorder(rec)
        set_params(bus, "coordinator", {"epsilon_q": 0.15}, who="reset")
    events = [codec.decode(m.data) for m in read_recording(path).messages
              if m.key == f"mobman/tparams/{keys.srv_param_events('coordinator')}"]
    assert [e["changes"] for e in events if e["who"] == "recorded"] == [{"epsilon_q": {"old": 0.15, "new": 0.2}}]


def test_the_simulator_answers_its_state(system):
    """srv/sim/state: the world in brief, as of the last published tick (another robot name: the
    controllers above do not see this clock)."""
    from shared.bus import Bus, BusSettings
    from sim.service import Simulator

    _, _, _, router = system
    with Running("sim", router, "tsim", cls=Simulator, extra=("--camera-every", "0")), \
            Bus(BusSettings(robot="tsim", mode="client", connect=[router.endpoint]), name="tester") as bus:
        first = wait_until(lambda: _state_or_none(bus, "sim"), timeout=20, what="the simulator's state")
        later = wait_until(lambda: (r := _state_or_none(bus, "sim")) and r["tick"] > first["tick"] + 5 and r,
                           timeout=20, what="ticks going on")
        body = later["state"]
        assert abs(body["tick"] - later["tick"]) <= 1 and abs(body["t"] - 0.05 * body["tick"]) < 1e-9  # read apart
        assert {"x", "y", "theta", "holding", "objects", "movers", "counters"} <= set(body)
        assert list_params(bus, "sim")[0]["params"] == []  # the simulator has no run-time parameters (yet)


def _state_or_none(bus, service):
    try:
        return state(bus, service, timeout=1.0)
    except ServiceQueryError:
        return None
