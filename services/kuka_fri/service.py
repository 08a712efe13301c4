"""kuka_fri bridge service: FRI 1.x over UDP <-> sensor/joints, cmd/arm.

Device setting: ``--bind`` host:port where the KRC sends its measurements (env
MOBMAN_BIND; the KRC's FRI configuration names this address). Every measurement
is answered at once from the UDP thread (joint-position commanding, integrating
``cmd/arm`` q̇ within the limits); ``sensor/joints`` goes out at ``--publish-rate``.
"""

from __future__ import annotations

import logging

import numpy as np

from services.kuka_fri import protocol as p
from services.kuka_fri.bridge import FriBridge, FriSettings
from shared import keys, robot
from shared.exceptions import SettingsError
from shared.runtime import DeviceBridge, main_for

NAME = "kuka_fri"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--bind", default=f"127.0.0.1:{p.DEFAULT_PORT}", help="host:port to receive FRI datagrams on (env MOBMAN_BIND)")
    parser.add_argument("--cmd-timeout", type=float, default=robot.BRIDGE_COMMAND_TIMEOUT, help="s after which cmd/arm is stale and the position is held")
    parser.add_argument("--publish-rate", type=float, default=100.0, help="Hz of sensor/joints")
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the UDP thread, 1..99 (0: off; needs CAP_SYS_NICE)")
    parser.add_argument("--arm-guard", choices=("on", "off"), default="on",
                        help="hold the arm when it would come within 2 mm of the floor or the platform body (shared/safety.py)")


def device_settings(args) -> FriSettings:
    try:
        bind = p.parse_host_port(args.bind)
    except ValueError as exc:
        raise SettingsError(f"--bind: {exc}") from exc
    if not 1.0 <= args.publish_rate <= 1000.0:
        raise SettingsError(f"--publish-rate {args.publish_rate} outside 1..1000 Hz")
    if not 0 <= args.rt_priority <= 99:
        raise SettingsError(f"--rt-priority {args.rt_priority} outside 0..99")
    return FriSettings(bind=bind, cmd_timeout=args.cmd_timeout, publish_rate=args.publish_rate, rt_priority=args.rt_priority,
                       arm_guard=args.arm_guard == "on")


class KukaFri(DeviceBridge):
    """kuka_fri bridge: FRI 1.x over UDP <-> sensor/joints, cmd/arm."""

    name = NAME
    thread_name = "fri-device"
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings):
        super().__init__(settings)
        fri = device_settings(settings.args)
        try:
            self.device = FriBridge(fri, lambda msg: self.publish_reading(keys.JOINTS, msg, "joints_rejected"))
        except OSError as exc:
            raise SettingsError(f"cannot bind {fri.bind[0]}:{fri.bind[1]}: {exc}") from exc

    def activate(self, node) -> None:
        super().activate(node)
        node.bus.subscribe(keys.CMD_ARM, lambda _k, msg: self.device.set_command(np.asarray(msg["qd"], dtype=float)))

    def describe(self) -> str:
        host, port = self.device.address
        return f"FRI on udp {host}:{port}"

    def deactivate(self) -> None:
        self.device.close()


def main(argv: list[str] | None = None) -> int:
    return main_for(KukaFri, argv)
