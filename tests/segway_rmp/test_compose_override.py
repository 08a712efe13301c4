"""deploy/docker-compose.hardware.yml agrees with the bridges: each MOBMAN_* it sets is an option of that bridge."""

import importlib
import re

import pytest

from shared.runtime import build_parser
from tests.conftest import ROOT

OVERRIDE = (ROOT / "deploy" / "docker-compose.hardware.yml").read_text()
RUNTIME_ENV = {"MOBMAN_ROBOT", "MOBMAN_TIME_MODE"}  # read by the runtime, not bridge options


def service_block(name: str) -> str:
    m = re.search(rf"^  {name}:\n(.*?)(?=^  [a-z0-9_]+:\n|\Z)", OVERRIDE, re.M | re.S)
    assert m, f"service {name} missing from the override"
    return m.group(1)


@pytest.mark.parametrize("name", ["segway_rmp", "sick_lms", "kuka_fri", "camera", "schunk_pg70"])
def test_bridge_service_runs_its_module_with_known_settings(name):
    block = service_block(name)
    assert f"command: python -m services.{name}\n" in block
    service = importlib.import_module(f"services.{name}.service")
    parser = build_parser(name, service.add_arguments)
    options = {a.dest.upper() for a in parser._actions}
    env = set(re.findall(r"^\s+(MOBMAN_[A-Z_]+):", block, re.M)) - RUNTIME_ENV
    assert env, f"{name} gets no device settings"
    unknown = {e for e in env if e.removeprefix("MOBMAN_") not in options}
    assert not unknown, f"{name}: {unknown} are not options of the bridge"


def test_the_simulator_is_kept_down():
    assert re.search(r"^  sim:\n    scale: 0\n", OVERRIDE, re.M)
