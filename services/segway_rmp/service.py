"""segway_rmp bridge service: cmd/wheels -> 0x413 at 50-100 Hz, status bursts -> sensor/odom.

The bridge's own safety layer listens to ``sensor/scan`` too: the forward speed it sends is
capped so that the base stops before what the laser sees (``--protective-field``, bridge.py).

Device settings: ``--interface`` (any python-can interface: socketcan, slcan,
virtual, ...), ``--channel``, ``--bitrate``; each also from ``MOBMAN_<NAME>``.
A realtime bridge on the runtime's Node: the device loop runs in its own thread,
the Zenoh callback only stores the latest command.
"""

from __future__ import annotations

import logging
import time

from services.segway_rmp import protocol as p
from services.segway_rmp.bridge import RmpBridge, RmpSettings
from shared import keys, robot
from shared.exceptions import SettingsError
from shared.runtime import DeviceBridge, main_for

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
    parser.add_argument("--protective-field", choices=("on", "off"), default="on",
                        help="cap the forward speed so the base stops before what sensor/scan sees (shared/safety.py)")


def device_settings(args) -> RmpSettings:
    try:
        return RmpSettings(
            interface=args.interface, channel=args.channel, bitrate=args.bitrate, rate=args.command_rate,
            cmd_timeout=args.cmd_timeout, turn_scale=args.turn_scale, velocity_scale=args.velocity_scale,
            slcan_open_wait=args.slcan_open_wait, protective_field=args.protective_field == "on",
        )
    except ValueError as exc:
        raise SettingsError(str(exc)) from exc


class SegwayRmp(DeviceBridge):
    """segway_rmp bridge: cmd/wheels -> 0x413, status bursts -> sensor/odom."""

    name = NAME
    thread_name = "rmp-device"
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings):
        super().__init__(settings)
        self.rmp = device_settings(settings.args)
        self.device = RmpBridge(self.rmp, lambda msg: self.publish_reading(keys.ODOM, msg, "odom_rejected"),
                                on_status=lambda msg: self.node.bus.publish(keys.telemetry(NAME, "status"), msg))

    def activate(self, node) -> None:
        super().activate(node)
        node.bus.subscribe(keys.CMD_WHEELS, lambda _k, m: self.device.set_command(m["u_left"], m["u_right"]))
        if self.rmp.protective_field:  # the laser's scans, from the sick_lms bridge (or the sim)
            node.bus.subscribe(keys.SCAN, lambda _k, m: self.device.field.on_scan(m, time.monotonic()))

    def describe(self) -> str:
        d = self.rmp
        return f"RMP on {d.interface}:{d.channel} at {d.bitrate} bit/s, commands at {d.rate:.0f} Hz"


def main(argv: list[str] | None = None) -> int:
    return main_for(SegwayRmp, argv)
