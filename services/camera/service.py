"""camera bridge service: frames from OpenCV's VideoCapture -> sensor/camera (the simulator's raw schema).

Device settings: ``--source`` (device index, ``firewire:N``, GStreamer pipeline, image
sequence pattern or video file), ``--size WxH``, ``--fps``, ``--exposure``,
``--calibration`` (OpenCV YAML from ``mobman calibrate camera``); each also from
``MOBMAN_<NAME>``. A realtime bridge on the runtime's Node: the capture loop runs in its
own thread. ``health/camera.stalled`` is 1 while the camera delivers nothing new. With
``--sequence-ticks`` (lockstep tests against the emulator) frames of an image sequence carry the
image's index as their tick.
"""

from __future__ import annotations

import logging
import time

from services.camera.bridge import CameraBridge, CameraSettings
from services.camera.calibration import (
    Calibration,
    default_calibration,
    load_calibration,
)
from services.camera.exceptions import CameraError
from shared import keys
from shared.exceptions import MessageError, SettingsError
from shared.runtime import DeviceBridge, main_for

NAME = "camera"
log = logging.getLogger(f"mobman.{NAME}")


def add_arguments(parser) -> None:
    parser.add_argument("--source", default="0", help="device index, firewire:N, GStreamer pipeline, "
                        "image sequence (dir/frame_%%06d.bmp) or video file (env MOBMAN_SOURCE)")
    parser.add_argument("--size", default="320x240", help="WxH of the published image (env MOBMAN_SIZE)")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second: at most this many are published (env MOBMAN_FPS)")
    parser.add_argument("--exposure", type=float, default=None, help="manual exposure in the backend's units (default: auto)")
    parser.add_argument("--calibration", default=None,
                        help="OpenCV YAML calibration (mobman calibrate camera); default: the simulator's intrinsics")
    parser.add_argument("--frame-timeout", type=float, default=0.5, help="s without a new frame: stalled")
    parser.add_argument("--sequence-ticks", action="store_true",
                        help="stamp each image of a sequence with its index as the tick (lockstep tests with the emulator)")
    parser.add_argument("--loop", action="store_true", help="play a video file or finished sequence again at its end")
    parser.add_argument("--capture-latency", type=float, default=0.0,
                        help="s from the exposure to VideoCapture.read returning: frames are stamped that much "
                        "earlier, so the visual servo's latency compensation covers it (env MOBMAN_CAPTURE_LATENCY)")


class Device:
    def __init__(self, settings: CameraSettings, calibration: Calibration, sequence_ticks: bool = False,
                 capture_latency: float = 0.0) -> None:
        self.settings = settings
        self.calibration = calibration
        self.sequence_ticks = sequence_ticks
        self.capture_latency = capture_latency


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise SettingsError(f"--size {text!r}: expected WxH, e.g. 640x480") from exc
    return w, h


def device_settings(args) -> Device:
    width, height = parse_size(args.size)
    try:
        settings = CameraSettings(source=str(args.source), width=width, height=height, rate=args.fps,
                                  exposure=args.exposure, frame_timeout=args.frame_timeout, loop=args.loop,
                                  every_frame=args.sequence_ticks)
        calibration = load_calibration(args.calibration) if args.calibration else default_calibration()
        calibration.scaled(width, height)  # refuse a size the calibration cannot be scaled to, now
    except (ValueError, CameraError) as exc:
        raise SettingsError(str(exc)) from exc
    if args.sequence_ticks and settings.loop:
        raise SettingsError("--sequence-ticks and --loop: a looped sequence repeats its ticks")
    latency = float(getattr(args, "capture_latency", 0.0))
    if not 0.0 <= latency <= 5.0:
        raise SettingsError(f"--capture-latency {latency}: expected 0 to 5 s")
    return Device(settings, calibration, args.sequence_ticks, latency)


class Camera(DeviceBridge):
    """camera bridge: frames through OpenCV's VideoCapture -> sensor/camera."""

    name = NAME
    thread_name = "camera-capture"
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings):
        super().__init__(settings)
        self.camera = device_settings(settings.args)
        self.clock: dict = {}
        self.device = CameraBridge(self.camera.settings, self.camera.calibration, self.publish_frame)

    def publish_frame(self, msg: dict) -> None:
        # --sequence-ticks (lockstep tests against the emulator only): the emulator names each image of
        # its sequence by the simulator's tick, so a frame is stamped with the tick it shows.
        node = self.node
        t0 = time.monotonic()
        tick = self.device.frame_index if self.camera.sequence_ticks else None
        if tick is not None and "dt" in self.clock:
            stamp = tick * self.clock["dt"]
        else:  # the time the frame was taken, as far as the bridge knows it (the servo uses it)
            stamp = time.time() - self.camera.capture_latency
        try:
            node.bus.publish(keys.CAMERA, msg, stamp=stamp, tick=tick)
        except MessageError as exc:
            node.health.count(f"camera_rejected_{exc.reason}")
        node.health.record_step(time.monotonic() - t0)  # loop_rate_hz = published frame rate

    def activate(self, node) -> None:
        super().activate(node)
        if self.camera.sequence_ticks:
            node.bus.subscribe(keys.CLOCK, lambda _k, m: self.clock.update(dt=m["dt"]))

    def describe(self) -> str:
        s = self.camera.settings
        rate = "every frame (one a tick)" if s.every_frame else f"at most {s.rate:.0f} Hz"
        return f"camera {s.source!r} at {s.width}x{s.height}, {rate}"


def main(argv: list[str] | None = None) -> int:
    return main_for(Camera, argv)
