"""kuka_fri bridge service: FRI 1.x over UDP <-> sensor/joints, cmd/arm.

Device setting: ``--bind`` host:port where the KRC sends its measurements (env
MOBMAN_BIND; the KRC's FRI configuration names this address). Every measurement
is answered at once from the UDP thread (joint-position commanding, integrating
``cmd/arm`` q̇ within the limits); ``sensor/joints`` goes out at ``--publish-rate``.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from shared import robot
from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, bridge_main
from services.kuka_fri import protocol as p
from services.kuka_fri.bridge import FriBridge, FriSettings

NAME = "kuka_fri"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--bind", default=f"127.0.0.1:{p.DEFAULT_PORT}", help="host:port to receive FRI datagrams on (env MOBMAN_BIND)")
    parser.add_argument("--cmd-timeout", type=float, default=robot.BRIDGE_COMMAND_TIMEOUT, help="s after which cmd/arm is stale and the position is held")
    parser.add_argument("--publish-rate", type=float, default=100.0, help="Hz of sensor/joints")
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the UDP thread, 1..99 (0: off; needs CAP_SYS_NICE)")


def device_settings(args) -> FriSettings:
    try:
        bind = p.parse_host_port(args.bind)
    except ValueError as exc:
        raise SettingsError(f"--bind: {exc}") from exc
    if not 1.0 <= args.publish_rate <= 1000.0:
        raise SettingsError(f"--publish-rate {args.publish_rate} outside 1..1000 Hz")
    if not 0 <= args.rt_priority <= 99:
        raise SettingsError(f"--rt-priority {args.rt_priority} outside 0..99")
    return FriSettings(bind=bind, cmd_timeout=args.cmd_timeout, publish_rate=args.publish_rate, rt_priority=args.rt_priority)


def run(settings, device: FriSettings) -> None:
    node: Node | None = None

    def publish_joints(msg: dict) -> None:
        t0 = time.monotonic()
        try:
            node.bus.publish("sensor/joints", msg)
        except MessageError as exc:
            node.health.count(f"joints_rejected_{exc.reason}")
        node.health.record_step(time.monotonic() - t0)

    def on_arm(_key: str, msg: dict) -> None:
        bridge.set_command(np.asarray(msg["qd"], dtype=float))

    try:
        bridge = FriBridge(device, publish_joints)
    except OSError as exc:
        log.error("cannot bind %s:%d: %s", device.bind[0], device.bind[1], exc)
        raise SystemExit(2) from exc
    try:
        with Node(settings, health_extra=bridge.health, announce=False) as node:
            node.bus.subscribe("cmd/arm", on_arm)
            node.announce()
            device_thread = threading.Thread(target=bridge.run, args=(node.stopping,), name="fri-device", daemon=True)
            device_thread.start()
            log.info("FRI on udp %s:%d", *bridge.address)
            node.stopping.wait()
            device_thread.join(timeout=3.0)
    finally:
        bridge.close()


def main(argv: list[str] | None = None) -> int:
    return bridge_main(NAME, add_arguments, device_settings, run, argv, __doc__)
