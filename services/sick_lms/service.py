"""sick_lms bridge service: LMS291 over RS-232/422 -> sensor/scan.

Device settings: ``--port`` (serial device), ``--baud`` (38400 or 500000 after the
switch from the power-on 9600), ``--resolution`` (1.0 or 0.5 deg, 180 deg variant);
each also from ``MOBMAN_<NAME>``. A realtime bridge on the runtime's Node: the
serial loop runs in its own thread; nothing blocks the Zenoh side.
"""

from __future__ import annotations

import logging
import threading
import time

from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, bridge_main
from services.sick_lms.bridge import LmsBridge, LmsSettings

NAME = "sick_lms"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--port", default="/dev/ttyUSB0", help="serial device of the scanner (env MOBMAN_PORT)")
    parser.add_argument("--baud", type=int, default=500000, help="rate after the handshake: 38400 or 500000 (env MOBMAN_BAUD)")
    parser.add_argument("--resolution", type=float, default=1.0, help="angular resolution in deg: 1.0 (181 beams) or 0.5 (361) (env MOBMAN_RESOLUTION)")
    parser.add_argument("--scan-timeout", type=float, default=0.5, help="s without a scan before the scanner counts as lost")
    parser.add_argument("--baud-switch-wait", type=float, default=0.3, help="s to wait after a baud change (250-500 ms)")


def device_settings(args) -> LmsSettings:
    try:
        return LmsSettings(port=args.port, baud=args.baud, resolution=args.resolution,
                           scan_timeout=args.scan_timeout, baud_switch_wait=args.baud_switch_wait)
    except ValueError as exc:
        raise SettingsError(str(exc)) from exc


def run(settings, device: LmsSettings) -> None:
    node: Node | None = None

    def publish_scan(msg: dict) -> None:
        t0 = time.monotonic()
        try:
            node.bus.publish("sensor/scan", msg)
        except MessageError as exc:
            node.health.count(f"scan_rejected_{exc.reason}")
        node.health.record_step(time.monotonic() - t0)  # loop_rate_hz = scans/s

    bridge = LmsBridge(device, publish_scan)
    with Node(settings, health_extra=bridge.health) as node:
        device_thread = threading.Thread(target=bridge.run, args=(node.stopping,), name="lms-device", daemon=True)
        device_thread.start()
        log.info("LMS291 on %s, %d baud, %.1f deg", device.port, device.baud, device.resolution)
        node.stopping.wait()
        device_thread.join(timeout=3.0)


def main(argv: list[str] | None = None) -> int:
    return bridge_main(NAME, add_arguments, device_settings, run, argv, __doc__)
