"""Every Zenoh key of the robot's key space, named once.

A key here is the suffix under ``mobman/<robot>/`` (the bus adds the prefix).
``PUBLISHER`` says which process rightfully publishes each key; the schemas of
the keys are in ``shared/messages.py`` and the whole table, with fields and
rates, is in docs/messages.md.
"""

from __future__ import annotations

from shared import processes as proc

# --- time and sensors: the simulator (or the hardware bridges) ------------------
CLOCK = "clock"
ODOM = "sensor/odom"
SCAN = "sensor/scan"
JOINTS = "sensor/joints"
CAMERA = "sensor/camera"
GRIPPER = "sensor/gripper"
TRUTH_STATE = "truth/state"  # ground truth: for the run's evaluation only, never for control
TRUTH_EVENTS = "truth/events"

# --- estimates and decisions ------------------------------------------------------
POSE = "state/pose"
MARKER = "perception/marker"
WEIGHTS = "coord/weights"
PLAN = "coord/plan"
ROUTE = "plan/route"  # the route layer's route to the platform target (platform control)

# --- commands ---------------------------------------------------------------------------
CMD_WHEELS = "cmd/wheels"
CMD_ARM = "cmd/arm"
CMD_GRIPPER = "cmd/gripper"
COMMANDS = (CMD_WHEELS, CMD_ARM, CMD_GRIPPER)

# --- free-form keys ---------------------------------------------------------------------
ALIVE_ALL = "alive/*"


def alive(service: str) -> str:
    """The liveliness token of a process: present while it runs."""
    return f"alive/{service}"


def health(service: str) -> str:
    """The 1 Hz health report of a process."""
    return f"health/{service}"


def telemetry(service: str, topic: str) -> str:
    """A controller's internal figures (weights, competition terms) for the timeline and plots."""
    return f"telemetry/{service}/{topic}"


# --- a service's run-time interface (shared/service_interface.py) ------------------------
SRV_PARAM_EVENTS_ALL = "srv/*/params/events"


def srv_state(service: str) -> str:
    """Queryable: the service's current state (platform's phi, v, weights; filter pose; phase; ...)."""
    return f"srv/{service}/state"


def srv_params(service: str) -> str:
    """Queryable: list, get and set the service's run-time parameters (docs/parameters.md)."""
    return f"srv/{service}/params"


def srv_param_events(service: str) -> str:
    """Publication: every accepted parameter change (who, old -> new, the tick)."""
    return f"srv/{service}/params/events"


# The one rightful publisher of every schema key (the simulator's keys come from
# the hardware bridges on the real robot).
PUBLISHER: dict[str, str] = {
    CLOCK: proc.SIM,
    ODOM: proc.SIM,
    SCAN: proc.SIM,
    JOINTS: proc.SIM,
    CAMERA: proc.SIM,
    GRIPPER: proc.SIM,
    TRUTH_STATE: proc.SIM,
    TRUTH_EVENTS: proc.SIM,
    POSE: proc.LOCALIZATION,
    MARKER: proc.PERCEPTION,
    WEIGHTS: proc.COORDINATOR,
    PLAN: proc.COORDINATOR,
    ROUTE: proc.PLATFORM_CONTROL,
    CMD_WHEELS: proc.PLATFORM_CONTROL,
    CMD_ARM: proc.ARM_CONTROL,
    CMD_GRIPPER: proc.COORDINATOR,
}
