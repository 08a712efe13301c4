"""The processes of a mobman system, named once: who runs, and which module starts it.

``mobman run``, ``mobman service``, the coordinator's supervisor and the
compose file all take their lists from here (a test checks docker-compose.yml).
"""

from __future__ import annotations

SIM = "sim"
LOCALIZATION = "localization"
PERCEPTION = "perception"
PLATFORM_CONTROL = "platform_control"
ARM_CONTROL = "arm_control"
COORDINATOR = "coordinator"

# The controllers, in the order mobman run starts them (the simulator comes last,
# once every controller's liveliness token is up, so tick 0 is heard by all).
CONTROLLERS = (LOCALIZATION, PERCEPTION, PLATFORM_CONTROL, ARM_CONTROL, COORDINATOR)
# What the coordinator's safety supervisor requires to be alive.
SUPERVISED = (SIM, LOCALIZATION, PERCEPTION, PLATFORM_CONTROL, ARM_CONTROL)
# The processes that read the scenario (each is handed the run's one validated file;
# each class says so with ``needs_scenario``, and a test checks the two agree).
SCENARIO_READERS = (SIM, LOCALIZATION, PERCEPTION, PLATFORM_CONTROL, ARM_CONTROL, COORDINATOR)
# Hardware bridges: they replace the simulator on the real robot.
BRIDGES = ("segway_rmp", "sick_lms", "kuka_fri", "camera", "schunk_pg70")

SERVICES = (SIM, *CONTROLLERS, *BRIDGES)


def module_for(name: str) -> str:
    """The Python module that ``python -m`` runs for a process name."""
    if name == SIM:
        return "sim"
    if name in CONTROLLERS or name in BRIDGES:
        return f"services.{name}"
    raise KeyError(f"unknown process {name!r}; known: {', '.join(SERVICES)}")
