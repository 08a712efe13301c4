"""schunk_pg70 bridge service: cmd/gripper -> SMP motion commands, GET_STATE -> sensor/gripper.

Device settings: ``--interface`` (any python-can interface: socketcan, slcan, virtual,
...), ``--channel``, ``--bitrate``, ``--module``; each also from ``MOBMAN_<NAME>``. A
realtime bridge on the runtime's Node: the device loop runs in its own thread, the Zenoh
callbacks only store the latest command.

``sensor/gripper.holding`` carries the name of the object the fingers block on. The PG70
only knows that it is blocked, so the name is the pick object of the coordinator's current
task (``coord/plan.task`` in the ``--scenario``, as perception names the marker it servoes),
or ``object`` without a plan.
"""

from __future__ import annotations

import logging
import threading

from services.schunk_pg70.bridge import Pg70Bridge, Pg70Settings
from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, bridge_main
from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

NAME = "schunk_pg70"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--interface", default="socketcan", help="python-can interface: socketcan, slcan, virtual, ... (env MOBMAN_INTERFACE)")
    parser.add_argument("--channel", default="can0", help="CAN channel: can0, /dev/ttyACM0 for slcan, ... (env MOBMAN_CHANNEL)")
    parser.add_argument("--bitrate", type=int, default=500000, help="CAN bit rate (env MOBMAN_BITRATE)")
    parser.add_argument("--module", type=int, default=12, help="SMP module id, 1..255 (CAN 0x500/0x700 + id)")
    parser.add_argument("--grip-current", type=float, default=2.0, help="A, current limit of MOVE_GRIP (grip force)")
    parser.add_argument("--open-mm", type=float, default=68.0, help="mm, opening of an open gripper")
    parser.add_argument("--poll-rate", type=float, default=20.0, help="Hz of GET_STATE and sensor/gripper")
    parser.add_argument("--device-timeout", type=float, default=0.5, help="s without an answer: the module is lost")
    parser.add_argument("--slcan-open-wait", type=float, default=2.0, help="s to wait after opening an slcan port")
    parser.add_argument("--scenario", default=None, help="scenario file, to name the held object (env MOBMAN_SCENARIO)")


class Device:
    """The typed device settings and the scenario (for the held object's name)."""

    def __init__(self, settings: Pg70Settings, scenario) -> None:
        self.settings = settings
        self.scenario = scenario


def device_settings(args) -> Device:
    try:
        settings = Pg70Settings(
            interface=args.interface, channel=args.channel, bitrate=args.bitrate, module=args.module,
            grip_current=args.grip_current, open_mm=args.open_mm, poll_rate=args.poll_rate,
            device_timeout=args.device_timeout, slcan_open_wait=args.slcan_open_wait,
        )
        scenario = load_scenario(args.scenario or DEFAULT_SCENARIO)
    except (ValueError, ScenarioError) as exc:
        raise SettingsError(str(exc)) from exc
    return Device(settings, scenario)


def pick_name(scenario, plan: dict) -> str | None:
    """The pick object of the plan's task, None without a task."""
    index = plan.get("task")
    if index is None or not 0 <= int(index) < len(scenario.tasks):
        return None
    return scenario.tasks[int(index)].pick


def run(settings, device: Device) -> None:
    node: Node | None = None

    def publish_state(msg: dict) -> None:
        try:
            node.bus.publish("sensor/gripper", msg)
        except MessageError as exc:
            node.health.count(f"gripper_rejected_{exc.reason}")
        node.health.record_step(0.0)  # loop_rate_hz = sensor/gripper rate

    def on_plan(_key, plan: dict) -> None:
        name = pick_name(device.scenario, plan)
        if name is not None:
            bridge.holding_name = name

    bridge = Pg70Bridge(device.settings, publish_state)
    with Node(settings, health_extra=bridge.health, announce=False) as node:
        node.bus.subscribe("cmd/gripper", lambda _k, m: bridge.set_command(m["close"]))
        node.bus.subscribe("coord/plan", on_plan)
        node.announce()
        thread = threading.Thread(target=bridge.run, args=(node.stopping,), name="pg70-device", daemon=True)
        thread.start()
        s = device.settings
        log.info("PG70 module %d on %s:%s, state at %.0f Hz, grip current %.2f A", s.module, s.interface, s.channel,
                 s.poll_rate, s.grip_current)
        node.stopping.wait()
        thread.join(timeout=3.0)


def main(argv: list[str] | None = None) -> int:
    return bridge_main(NAME, add_arguments, device_settings, run, argv, __doc__)
