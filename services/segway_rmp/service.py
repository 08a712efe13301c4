"""segway_rmp bridge service: cmd/wheels -> 0x413 at 50-100 Hz, status bursts -> sensor/odom.

Device settings: ``--interface`` (any python-can interface: socketcan, slcan,
virtual, ...), ``--channel``, ``--bitrate``; each also from ``MOBMAN_<NAME>``.
A realtime bridge on the runtime's Node: the device loop runs in its own thread,
the Zenoh callback only stores the latest command.
"""

from __future__ import annotations

import logging
import threading
import time

from shared import robot
from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, bridge_main
from services.segway_rmp import protocol as p
from services.segway_rmp.bridge import RmpBridge, RmpSettings

NAME = "segway_rmp"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--interface", default="socketcan", help="python-can interface: socketcan, slcan, virtual, ... (env MOBMAN_INTERFACE)")
    parser.add_argument("--channel", default="can0", help="CAN channel: can0, /dev/ttyACM0 for slcan, ... (env MOBMAN_CHANNEL)")
    parser.add_argument("--bitrate", type=int, default=500000, help="CAN bit rate; the RMP uses 500 kbit/s (env MOBMAN_BITRATE)")
    parser.add_argument("--command-rate", type=float, default=50.0, help="Hz of 0x413, 10..100 (env MOBMAN_COMMAND_RATE)")
    parser.add_argument("--cmd-timeout", type=float, default=robot.BRIDGE_COMMAND_TIMEOUT, help="s after which cmd/wheels is stale and zero is sent")
    parser.add_argument("--turn-scale", choices=sorted(p.TURN_SCALES), default="deg7.8", help="0x413 turn units: deg/s x 7.8 or rad/s x 1024/pi")
    parser.add_argument("--velocity-scale", type=int, default=16, help="configuration 10 sent at start-up, 0..16 (x1/16)")
    parser.add_argument("--slcan-open-wait", type=float, default=2.0, help="s to wait after opening an slcan port")


def device_settings(args) -> RmpSettings:
    try:
        return RmpSettings(
            interface=args.interface, channel=args.channel, bitrate=args.bitrate, rate=args.command_rate,
            cmd_timeout=args.cmd_timeout, turn_scale=args.turn_scale, velocity_scale=args.velocity_scale,
            slcan_open_wait=args.slcan_open_wait,
        )
    except ValueError as exc:
        raise SettingsError(str(exc)) from exc


def run(settings, device: RmpSettings) -> None:
    node: Node | None = None

    def publish_odom(msg: dict) -> None:
        t0 = time.monotonic()
        try:
            node.bus.publish("sensor/odom", msg)
        except MessageError as exc:  # a reading beyond the schema: count it, never crash
            node.health.count(f"odom_rejected_{exc.reason}")
        node.health.record_step(time.monotonic() - t0)  # loop_rate_hz = odometry rate

    def publish_status(msg: dict) -> None:
        node.bus.publish("telemetry/segway_rmp/status", msg)

    bridge = RmpBridge(device, publish_odom, on_status=publish_status)
    with Node(settings, health_extra=bridge.health, announce=False) as node:
        node.bus.subscribe("cmd/wheels", lambda _k, m: bridge.set_command(m["u_left"], m["u_right"]))
        node.announce()
        device_thread = threading.Thread(target=bridge.run, args=(node.stopping,), name="rmp-device", daemon=True)
        device_thread.start()
        log.info("RMP on %s:%s at %d bit/s, commands at %.0f Hz", device.interface, device.channel, device.bitrate, device.rate)
        node.stopping.wait()
        device_thread.join(timeout=3.0)


def main(argv: list[str] | None = None) -> int:
    return bridge_main(NAME, add_arguments, device_settings, run, argv, __doc__)
