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

from services.schunk_pg70.bridge import Pg70Bridge, Pg70Settings
from shared import keys
from shared.exceptions import MessageError, SettingsError
from shared.runtime import DeviceBridge, main_for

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


def device_settings(args) -> Pg70Settings:
    try:
        settings = Pg70Settings(
            interface=args.interface, channel=args.channel, bitrate=args.bitrate, module=args.module,
            grip_current=args.grip_current, open_mm=args.open_mm, poll_rate=args.poll_rate,
            device_timeout=args.device_timeout, slcan_open_wait=args.slcan_open_wait,
        )
    except ValueError as exc:
        raise SettingsError(str(exc)) from exc
    return settings


def pick_name(scenario, plan: dict) -> str | None:
    """The pick object of the plan's task, None without a task."""
    index = plan.get("task")
    if index is None or not 0 <= int(index) < len(scenario.tasks):
        return None
    return scenario.tasks[int(index)].pick


class SchunkPg70(DeviceBridge):
    """schunk_pg70 bridge: cmd/gripper -> SMP over CAN, module state -> sensor/gripper."""

    name = NAME
    thread_name = "pg70-device"
    needs_scenario = True  # to name the held object
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings):
        super().__init__(settings)
        self.pg70 = device_settings(settings.args)
        self.scenario = settings.scenario
        self.device = Pg70Bridge(self.pg70, self.publish_state)

    def publish_state(self, msg: dict) -> None:
        node = self.node
        try:
            node.bus.publish(keys.GRIPPER, msg)
        except MessageError as exc:
            node.health.count(f"gripper_rejected_{exc.reason}")
        node.health.record_step(0.0)  # loop_rate_hz = sensor/gripper rate

    def on_plan(self, _key, plan: dict) -> None:
        name = pick_name(self.scenario, plan)
        if name is not None:
            self.device.holding_name = name

    def activate(self, node) -> None:
        super().activate(node)
        node.bus.subscribe(keys.CMD_GRIPPER, lambda _k, m: self.device.set_command(m["close"]))
        node.bus.subscribe(keys.PLAN, self.on_plan)

    def describe(self) -> str:
        s = self.pg70
        return (f"PG70 module {s.module} on {s.interface}:{s.channel}, state at {s.poll_rate:.0f} Hz, "
                f"grip current {s.grip_current:.2f} A")


def main(argv: list[str] | None = None) -> int:
    return main_for(SchunkPg70, argv)
