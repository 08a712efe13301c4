"""shared/params.py in process: declarations, validation, changes applied at their tick, atomically."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import pytest

from shared.params import Param, ParamError, ParamSet, parse_value


class Noise(NamedTuple):
    slip: float = 0.03


@dataclass(frozen=True)
class Inner:
    tau: float = 0.1
    lo: float = 1.0
    hi: float = 2.0
    noise: Noise = Noise()

    def __post_init__(self):
        if self.hi <= self.lo:
            raise ValueError(f"hi must exceed lo, got {self.hi} <= {self.lo}")


@dataclass(frozen=True)
class Config:
    inner: Inner = field(default_factory=Inner)
    n: int = 3
    on: bool = True


class Root:
    def __init__(self):
        self.config = Config()


DECLS = (
    Param("tau", "config.inner.tau", "float", "s", 0.01, 5.0, "a time constant"),
    Param("lo", "config.inner.lo", "float", "m", 0.0, 10.0, "lower"),
    Param("hi", "config.inner.hi", "float", "m", 0.0, 10.0, "upper"),
    Param("slip", "config.inner.noise.slip", "float", "-", 0.0, 0.5, "in a NamedTuple"),
    Param("n", "config.n", "int", "-", 1, 10, "an integer"),
    Param("on", "config.on", "bool", "-", 0, 0, "a switch"),
    Param("v_max", "config.inner.hi", "float", "m/s", 0.0, 1.0, "a limit", safety=True),
)


@pytest.fixture
def ps():
    return ParamSet(Root(), DECLS[:-1])


def test_values_and_defaults_come_from_the_live_configuration(ps):
    assert ps.values() == {"tau": 0.1, "lo": 1.0, "hi": 2.0, "slip": 0.03, "n": 3, "on": True}
    listed = {p["name"]: p for p in ps.listing()}
    assert listed["tau"] == {"name": "tau", "type": "float", "unit": "s", "default": 0.1, "value": 0.1,
                             "description": "a time constant", "safety": False, "min": 0.01, "max": 5.0}
    assert "min" not in listed["on"]


def test_a_change_applies_at_its_tick_and_not_before(ps):
    ps.propose({"tau": 0.5, "slip": 0.1}, tick=10, who="t")
    assert ps.apply_due(9) == [] and ps.values()["tau"] == 0.1
    events = ps.apply_due(10)
    assert events == [{"who": "t", "tick": 10, "requested_tick": 10, "seq": 1,
                       "changes": {"tau": {"old": 0.1, "new": 0.5}, "slip": {"old": 0.03, "new": 0.1}}}]
    assert ps.root.config.inner.tau == 0.5 and ps.root.config.inner.noise == Noise(0.1)
    assert ps.defaults["tau"] == 0.1 and ps.apply_due(11) == []


@pytest.mark.parametrize("values, reason", [
    ({"tau": "abc"}, "wrong_type"), ({"tau": True}, "wrong_type"), ({"n": 2.5}, "wrong_type"), ({"on": 1}, "wrong_type"),
    ({"tau": 9.0}, "out_of_range"), ({"n": 0}, "out_of_range"), ({"tau": float("nan")}, "wrong_type"),
    ({"nope": 1.0}, "unknown"), ({}, "empty"),
    ({"hi": 0.5}, "rule"),  # Inner's own check: hi > lo
    ({"tau": 0.2, "lo": 3.0}, "rule"),  # one bad value refuses the whole change
])
def test_a_refused_change_says_why_and_changes_nothing(ps, values, reason):
    before = ps.values()
    with pytest.raises(ParamError) as err:
        ps.propose(values, tick=None, who="t")
    assert err.value.reason == reason and str(err.value)
    assert ps.apply_due(100) == [] and ps.values() == before and ps.pending() == []


def test_a_change_is_checked_against_the_changes_queued_before_it(ps):
    ps.propose({"lo": 1.8}, tick=5, who="a")
    with pytest.raises(ParamError, match="hi must exceed lo"):
        ps.propose({"hi": 1.5}, tick=6, who="b")  # after lo=1.8 applies, hi=1.5 breaks the rule
    ps.propose({"hi": 1.5}, tick=4, who="b")  # before it: fine on its own ...
    events = ps.apply_due(5)
    assert [e["who"] for e in events] == ["b", "a"]  # in tick order
    assert "refused" in events[1] and ps.values()["lo"] == 1.0 and ps.values()["hi"] == 1.5  # ... the later one is dropped


def test_ints_accept_whole_floats_and_values_parse_from_the_command_line(ps):
    ps.propose({"n": 4.0, "on": parse_value("false"), "tau": parse_value("0.25")}, tick=None, who="t")
    ps.apply_due(None)
    assert ps.values()["n"] == 4 and isinstance(ps.values()["n"], int) and ps.values()["on"] is False
    assert parse_value("3") == 3 and parse_value("x1") == "x1"


def test_a_safety_limit_has_a_hard_bound():
    ps = ParamSet(Root(), (DECLS[-1],))
    with pytest.raises(ParamError, match="hard bound"):
        ps.propose({"v_max": 1.5}, tick=None, who="t")


def test_a_wrong_path_or_a_duplicate_fails_at_start_up():
    with pytest.raises(AttributeError):
        ParamSet(Root(), (Param("x", "config.inner.nope", "float", "-", 0, 1, "x"),))
    with pytest.raises(ValueError, match="twice"):
        ParamSet(Root(), (DECLS[0], DECLS[0]))


def test_a_parameter_file_names_services_and_ticks(tmp_path):
    from shared.param_client import ServiceQueryError, load_param_file

    good = tmp_path / "good.toml"
    good.write_text('[platform_control]\ntau = 0.2\n\n[[at]]\ntick = 40\nservice = "coordinator"\nset = { tau = 0.5 }\n')
    changes = load_param_file(good, ("platform_control", "coordinator"))
    assert [(c.service, c.values, c.tick) for c in changes] == [("platform_control", {"tau": 0.2}, None),
                                                                ("coordinator", {"tau": 0.5}, 40)]
    for text, what in (("[nosuch]\nx = 1\n", "nosuch"), ('[[at]]\ntick = -1\nservice = "coordinator"\nset = {tau = 1}\n', "tick"),
                       ('[[at]]\ntick = 3\nservice = "coordinator"\n', "exactly"), ("tau = [\n", "Invalid value")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ServiceQueryError, match=what) as err:
            load_param_file(bad, ("platform_control", "coordinator"))
        assert err.value.reason == "bad_file" and str(bad) in str(err.value)


def test_mobman_run_refuses_a_bad_parameter_file_before_starting_anything(tmp_path, capsys):
    from shared.cli import main
    from tests.conftest import free_port

    bad = tmp_path / "bad.toml"
    bad.write_text("[platform_controll]\ntau = 0.2\n")
    out = tmp_path / "out"
    assert main(["run", "--params", str(bad), "--out", str(out), "--listen", f"tcp/127.0.0.1:{free_port()}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "platform_controll" in err and not out.exists()


def test_the_service_interface_on_the_in_memory_bus():
    """The same queryables on shared.transport.MemoryHub (the runtime's fast-test transport)."""
    from shared.bus import Bus, BusSettings
    from shared.service_interface import ServiceInterface
    from shared.transport import MemoryHub

    hub = MemoryHub()
    root = Root()
    iface = ServiceInterface("demo", ParamSet(root, DECLS[:-1]), lambda: {"n": root.config.n})
    with Bus(BusSettings(robot="r"), "demo", hub.transport()) as svc, Bus(BusSettings(robot="r"), "cli", hub.transport()) as cli:
        events = []
        cli.subscribe("srv/demo/params/events", lambda _k, m: events.append(m))
        iface.declare(svc)
        iface.apply_due(3)
        assert cli.query("srv/demo/state")[0] == {"ok": True, "service": "demo", "tick": 3, "stamp": None, "state": {"n": 3}}
        refused = cli.query("srv/demo/params", {"op": "set", "values": {"n": 2}, "at_tick": 3})[0]
        assert refused["ok"] is False and refused["reason"] == "past_tick"
        accepted = cli.query("srv/demo/params", {"op": "set", "values": {"n": 5}})[0]
        assert accepted["applies_at_tick"] == 4 and accepted["accepted"] == {"n": 5}
        assert cli.query("srv/demo/params", {"op": "nope"})[0]["reason"] == "bad_request"
        iface.apply_due(4)
        assert cli.query("srv/*/state")[0]["state"] == {"n": 5}
        assert [e["changes"] for e in events] == [{"n": {"old": 3, "new": 5}}] and events[0]["who"] == "cli"
