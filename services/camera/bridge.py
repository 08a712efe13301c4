"""Camera device side of the bridge: frames from OpenCV's VideoCapture, checked, undistorted. Zenoh-free.

``CameraBridge.run(stop)``: open the source, then read frames; each good, new frame is
undistorted (calibration file) and becomes ``on_frame(msg)`` (``sensor/camera``, the
simulator's raw ``bgr8`` schema) at most at ``rate`` Hz. A frame of the wrong size or layout
is counted and dropped; a frame byte-for-byte equal to the one before is a frozen camera
(a real sensor's noise never repeats) and is not published either. No new frame for
``frame_timeout`` marks the camera ``stalled`` in health and reopens it; nothing stale is
ever republished, so perception's input ages out and it reports the marker unseen.

Sources (``--source``): a device index (``0``: V4L2 webcams, OpenCV's default backend),
``firewire:N`` (OpenCV's IIDC/DC1394 backend where it is built in: the Fire-i), a GStreamer
pipeline (any string with ``!``, where OpenCV has GStreamer), an image-sequence pattern
(``dir/frame_%06d.bmp``: OpenCV's CAP_IMAGES; a sequence still being written is followed
as it grows, which is how the emulator feeds it) or a video file.
"""

from __future__ import annotations

import hashlib
import logging
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from services.camera.calibration import Calibration, Undistorter
from services.camera.exceptions import BadFrame, CameraError

log = logging.getLogger("mobman.camera")

COUNTER_NAMES = (
    "frames_read", "frames_published", "bad_frames", "frozen_frames", "empty_reads", "stalls", "opens",
    "open_failures", "rate_skipped", "callback_errors", "end_of_file",
)
EMPTY_READ_WAIT = 0.002  # s between reads of a sequence whose next image is not there yet


@dataclass(frozen=True)
class CameraSettings:
    source: str = "0"
    width: int = 320  # size of the published image (the source is asked for it; resized if it differs)
    height: int = 240
    rate: float = 30.0  # Hz, at most this many frames are published
    exposure: float | None = None  # backend units (V4L2: 100 us steps); None: automatic
    frame_timeout: float = 0.5  # s without a new frame: stalled
    reopen_wait: float = 0.5  # s between attempts to open a failed source
    loop: bool = False  # a video file / finished sequence starts again at its end
    # Publish every new frame, never rate-limited: an image sequence whose images are ticks
    # (--sequence-ticks, lockstep) must lose none, or the tick's consumers wait for it in vain.
    every_frame: bool = False

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"image size {self.width}x{self.height} outside 16..4096")
        if not 0.5 <= self.rate <= 240.0:
            raise ValueError(f"rate {self.rate} Hz outside 0.5..240")
        if not 0.05 <= self.frame_timeout <= 10.0:
            raise ValueError(f"frame timeout {self.frame_timeout} s outside 0.05..10")


def source_kind(source: str) -> str:
    """device | firewire | gstreamer | sequence | file."""
    if source.isdigit():
        return "device"
    if source.startswith("firewire:"):
        return "firewire"
    if "!" in source:
        return "gstreamer"
    if "%" in source:
        return "sequence"
    return "file"


def newest_in_sequence(pattern: str, back: int = 0) -> Path:
    """The existing file of a ``printf``-style sequence pattern with the highest index (``back``: the
    one that many before it). CameraError if there is none."""
    path = Path(pattern)
    match = re.fullmatch(r"(.*)%(0?\d*)d(.*)", path.name)
    if match is None:
        raise CameraError(f"sequence pattern {pattern!r} has no %d / %0Nd field")
    head, _, tail = match.groups()
    numbered = re.compile(re.escape(head) + r"(\d+)" + re.escape(tail))
    found = sorted((int(m.group(1)), c) for c in (path.parent.iterdir() if path.parent.is_dir() else ())
                   if (m := numbered.fullmatch(c.name)))
    if len(found) <= back:
        raise CameraError(f"the sequence {pattern!r} has {len(found)} images, {back + 1} needed")
    return found[-1 - back][1]


def sequence_index(path: Path) -> int:
    """The number in a sequence file's name (the last run of digits)."""
    digits = re.findall(r"\d+", path.name)
    if not digits:
        raise CameraError(f"{path.name} has no index")
    return int(digits[-1])


def quiet_opencv() -> None:
    """OpenCV logs a warning for every read of a sequence image not yet written: keep to errors."""
    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except AttributeError:  # builds without the logging module
        pass


def open_capture(settings: CameraSettings) -> tuple[cv2.VideoCapture, dict]:
    """The VideoCapture of the source, with rate, size and exposure asked for where that means anything.

    Returns the capture and what the backend accepted (``set`` returned True) of each property.
    Raises CameraError when the source cannot be opened.
    """
    kind, src = source_kind(settings.source), settings.source
    if kind == "device":
        cap = cv2.VideoCapture(int(src))
    elif kind == "firewire":
        cap = cv2.VideoCapture(int(src.split(":", 1)[1] or 0), cv2.CAP_FIREWIRE)
    elif kind == "gstreamer":
        cap = cv2.VideoCapture(src, cv2.CAP_GSTREAMER)
    elif kind == "sequence":
        # Open near the newest image, not at the first: a live sequence's backlog is stale. OpenCV
        # takes a file without a successor for a single image, so open at the one before the newest
        # and drop it (CameraBridge skips the first read of a sequence).
        first = newest_in_sequence(src, back=1)
        cap = cv2.VideoCapture(str(first), cv2.CAP_IMAGES)
    else:
        cap = cv2.VideoCapture(src)
    if not cap.isOpened():
        cap.release()
        raise CameraError(f"cannot open camera source {src!r} ({kind})")
    accepted: dict = {"backend": cap.getBackendName()}
    if kind == "sequence":
        accepted["first_index"] = sequence_index(first)
    if kind in ("device", "firewire"):  # files and pipelines have their own size and rate
        accepted["width"] = bool(cap.set(cv2.CAP_PROP_FRAME_WIDTH, settings.width))
        accepted["height"] = bool(cap.set(cv2.CAP_PROP_FRAME_HEIGHT, settings.height))
        accepted["fps"] = bool(cap.set(cv2.CAP_PROP_FPS, settings.rate))
        if settings.exposure is not None:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 = manual; other backends ignore or refuse it
            accepted["exposure"] = bool(cap.set(cv2.CAP_PROP_EXPOSURE, settings.exposure))
    return cap, accepted


def check_frame(frame: np.ndarray | None) -> np.ndarray:
    """A readable BGR image, or BadFrame."""
    if frame is None or not isinstance(frame, np.ndarray):
        raise BadFrame("no image")
    if frame.dtype != np.uint8:
        raise BadFrame(f"pixel type {frame.dtype}, expected uint8")
    if frame.ndim == 2:
        raise BadFrame("a one-channel image (raw Bayer or grey): not the configured bgr8")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise BadFrame(f"image of shape {frame.shape}, expected (H, W, 3)")
    return frame


def fit_frame(frame: np.ndarray, cal: Calibration) -> np.ndarray:
    """The frame at the calibrated size: resized when the aspect ratio agrees, else BadFrame."""
    h, w = frame.shape[:2]
    if (w, h) == (cal.width, cal.height):
        return frame
    if abs(w / h - cal.width / cal.height) > 0.01:
        raise BadFrame(f"frame is {w}x{h}, the camera is configured for {cal.width}x{cal.height}")
    return cv2.resize(frame, (cal.width, cal.height), interpolation=cv2.INTER_AREA)


def frame_message(image: np.ndarray, K: np.ndarray) -> dict:
    """sensor/camera: the simulator's raw schema (bgr8, row-major bytes, K 3x3)."""
    h, w = image.shape[:2]
    return {"width": int(w), "height": int(h), "encoding": "bgr8",
            "data": np.ascontiguousarray(image, dtype=np.uint8).tobytes(), "K": np.asarray(K, dtype=float)}


class CameraBridge:
    def __init__(self, settings: CameraSettings, calibration: Calibration, on_frame: Callable[[dict], None],
                 capture_factory: Callable[[], tuple[cv2.VideoCapture, dict]] | None = None) -> None:
        self.settings = settings
        self.calibration = calibration.scaled(settings.width, settings.height)
        self.undistort = Undistorter(self.calibration)
        self.on_frame = on_frame
        self.counters = {k: 0 for k in COUNTER_NAMES}
        self.stalled = True  # until the first frame
        self.accepted: dict = {}
        self.latency: deque[float] = deque(maxlen=500)  # s, read returned -> published
        self._capture_factory = capture_factory or (lambda: open_capture(settings))
        self._cap: cv2.VideoCapture | None = None
        self._last_digest: bytes | None = None
        self._last_new = 0.0
        self._next_publish = 0.0
        # Index of the last image read from a sequence (None for other sources): in lockstep the
        # emulator numbers its images by the simulator's tick, so the service stamps frames with it.
        self.frame_index: int | None = None

    def health(self) -> dict:
        lat = np.array(self.latency) * 1e3 if self.latency else None
        return {**self.counters, "stalled": int(self.stalled), "width": self.calibration.width,
                "height": self.calibration.height, "source_kind": source_kind(self.settings.source),
                "accepted": dict(self.accepted),
                "latency_p50_ms": float(np.median(lat)) if lat is not None else -1.0,
                "latency_p99_ms": float(np.percentile(lat, 99)) if lat is not None else -1.0}

    def handle_frame(self, frame: np.ndarray | None, now: float) -> bool:
        """Check, deduplicate, rate-limit, undistort and deliver one read frame. True if published."""
        self.counters["frames_read"] += 1
        try:
            image = fit_frame(check_frame(frame), self.calibration)
        except BadFrame as exc:
            self.counters["bad_frames"] += 1
            if self.counters["bad_frames"] in (1, 10, 100) or self.counters["bad_frames"] % 1000 == 0:
                log.warning("frame dropped (%d so far): %s", self.counters["bad_frames"], exc)
            return False
        digest = hashlib.blake2b(image.data, digest_size=16).digest()
        if digest == self._last_digest:
            self.counters["frozen_frames"] += 1  # the same picture again: not a new observation
            return False
        self._last_digest = digest
        self._last_new = now
        if self.stalled:
            log.info("camera delivers frames")
        self.stalled = False
        if not self.settings.every_frame and now < self._next_publish:
            self.counters["rate_skipped"] += 1
            return False
        period = 1.0 / self.settings.rate
        self._next_publish = max(self._next_publish + period, now + 0.5 * period)
        msg = frame_message(self.undistort(image), self.undistort.K)
        try:
            self.on_frame(msg)
        except Exception:  # a failing publisher must never stop the capture loop
            self.counters["callback_errors"] += 1
            if self.counters["callback_errors"] in (1, 10, 100) or self.counters["callback_errors"] % 1000 == 0:
                log.exception("publishing sensor/camera failed (%d so far)", self.counters["callback_errors"])
            return False
        self.counters["frames_published"] += 1
        self.latency.append(time.monotonic() - now)
        return True

    def check_stall(self, now: float) -> bool:
        """True (and counted once) when the camera has given nothing new for frame_timeout."""
        if not self.stalled and now - self._last_new > self.settings.frame_timeout:
            self.stalled = True
            self.counters["stalls"] += 1
            log.warning("no new frame for %.2f s: camera stalled", self.settings.frame_timeout)
        return self.stalled and now - self._last_new > self.settings.frame_timeout

    def _should_reopen(self, kind: str) -> bool:
        """Silent for two time-outs: reopen a device (it may have gone away and come back); a sequence
        only when there are images it has not read (it fell off the sequence, or is stuck on an
        unreadable file) or the sequence restarted: a writer that is merely slow is waited for."""
        if kind != "sequence" or self.frame_index is None:
            return True
        try:
            newest = sequence_index(newest_in_sequence(self.settings.source))
        except CameraError:
            return False  # nothing there at all: keep waiting at the next index
        return newest != self.frame_index

    # --- loop ---
    def _open(self) -> None:
        self._cap, self.accepted = self._capture_factory()
        first = self.accepted.get("first_index")
        self.frame_index = None if first is None else first - 1
        self.counters["opens"] += 1
        self._last_new = time.monotonic()
        log.info("camera source %r open (%s)", self.settings.source, self.accepted)

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def run(self, stop: threading.Event) -> None:
        quiet_opencv()
        kind = source_kind(self.settings.source)
        skip_first = False
        paced = kind == "file"  # a video file reads as fast as the disk: play it at the rate instead
        try:
            while not stop.is_set():
                if self._cap is None:
                    try:
                        self._open()
                        skip_first = kind == "sequence"
                    except CameraError as exc:
                        self.counters["open_failures"] += 1
                        if self.counters["open_failures"] in (1, 10) or self.counters["open_failures"] % 100 == 0:
                            log.warning("%s (%d failures)", exc, self.counters["open_failures"])
                        self.stalled = True
                        stop.wait(self.settings.reopen_wait)
                        continue
                ok, frame = self._cap.read()
                now = time.monotonic()
                if ok and self.frame_index is not None:
                    self.frame_index += 1  # CAP_IMAGES reads the files in order, one index a read
                if ok and skip_first:
                    skip_first = False  # the image before the newest, see open_capture
                elif ok:
                    self.handle_frame(frame, now)
                    if paced:
                        stop.wait(max(0.0, self._next_publish - time.monotonic()))
                else:
                    self.counters["empty_reads"] += 1
                    if kind == "file" and self.settings.loop:
                        self.counters["end_of_file"] += 1
                        self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    stop.wait(EMPTY_READ_WAIT)
                if (self.check_stall(time.monotonic()) and time.monotonic() - self._last_new > 2 * self.settings.frame_timeout
                        and self._should_reopen(kind)):
                    self._close()
        finally:
            self._close()
