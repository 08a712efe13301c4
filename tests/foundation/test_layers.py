"""The layer rule (docs/architecture.md, "Layers"): imports point down, never up.

* ``shared/`` imports neither ``services/`` nor ``sim/``;
* ``sim/`` imports no service;
* a controller imports no plotting, recording or run evaluation;
* one service imports no other service (they talk over the bus).

The test parses every module's imports (static ``import``/``from`` statements,
at any depth, including ones inside functions) with ``ast``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

from shared import processes

ROOT = Path(__file__).resolve().parents[2]
LAYERS = ("shared", "sim", "services")
# What a controller must not import: the figures, the recorder, the run's evaluation.
PLOTTING_AND_RECORDING = ("matplotlib", "mcap", "shared.figures", "shared.recording", "shared.evaluation",
                          "shared.commands")


def modules(layer: str) -> list[Path]:
    return sorted(p for p in (ROOT / layer).rglob("*.py") if ".venv" not in p.parts)


def imported(path: Path) -> list[str]:
    """Absolute names of every module the file imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.append(".".join(base + ([node.module] if node.module else [])))
            else:
                names.append(node.module or "")
    return names


def violations(layer: str, forbidden) -> list[str]:
    out = []
    for path in modules(layer):
        for name in imported(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden(path)):
                out.append(f"{path.relative_to(ROOT)} imports {name}")
    return out


def test_shared_imports_neither_services_nor_sim():
    assert violations("shared", lambda _p: ("services", "sim")) == []


def test_sim_imports_no_service():
    assert violations("sim", lambda _p: ("services",)) == []


def test_controllers_import_no_plotting_recording_or_evaluation():
    def forbidden(path: Path):
        service = path.relative_to(ROOT / "services").parts[0]
        return PLOTTING_AND_RECORDING if service in processes.CONTROLLERS else ()

    assert violations("services", forbidden) == []


def test_no_service_imports_another():
    """Services talk over the bus. The bring-up tools beside them (services/*.py: the hardware
    check) drive every bridge's codec, so they may import bridges, but no controller."""

    def forbidden(path: Path):
        parts = path.relative_to(ROOT / "services").parts
        if len(parts) == 1:
            return tuple(f"services.{s}" for s in processes.CONTROLLERS)
        return tuple(f"services.{s}" for s in (*processes.CONTROLLERS, *processes.BRIDGES) if s != parts[0])

    assert violations("services", forbidden) == []


def test_the_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """The rule can fail: a module of shared/ that imports a service is reported."""
    bad = ROOT / "shared" / "_layer_probe_tmp.py"
    bad.write_text("def f():\n    from services.coordinator import mission\n")
    try:
        found = violations("shared", lambda _p: ("services", "sim"))
    finally:
        bad.unlink()
    assert found == ["shared/_layer_probe_tmp.py imports services.coordinator"]


@pytest.mark.parametrize("name", processes.SERVICES)
def test_every_process_has_its_module(name):
    module = processes.module_for(name)
    assert (ROOT / module.replace(".", "/") / "__main__.py").exists()


@pytest.mark.parametrize("name", [*processes.CONTROLLERS, processes.SIM])
def test_needs_scenario_agrees_with_the_process_table(name):
    import importlib

    from shared.runtime import Process

    module = importlib.import_module("sim.service" if name == processes.SIM else f"services.{name}.service")
    classes = [c for c in vars(module).values()
               if isinstance(c, type) and issubclass(c, Process) and getattr(c, "name", None) == name]
    assert len(classes) == 1, f"{module.__name__} defines no Process named {name!r}"
    assert classes[0].needs_scenario == (name in processes.SCENARIO_READERS)


def test_compose_runs_every_controller_and_the_sim_waits_for_them():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    for name in (processes.SIM, *processes.CONTROLLERS):
        assert name in services, f"docker-compose.yml has no {name} service"
    wait_for = re.search(r"--wait-for (\S+)", services[processes.SIM]["command"]).group(1).split(",")
    assert set(processes.CONTROLLERS) <= set(wait_for)
