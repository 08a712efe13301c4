"""Camera emulator: a live image sequence on disk that OpenCV's VideoCapture follows, with faults.

The emulator is the camera: it writes one BMP a frame period (``frame_000123.bmp``, written
under a temporary name and renamed, so a reader never sees half a file) into a directory and
keeps only the last few; the bridge opens the pattern with ``--source DIR/frame_%06d.bmp``
(OpenCV's CAP_IMAGES waits at the next index until it exists, as a device waits for the
next exposure).

Frames come from the simulator's renderer (``sim.camera.render_camera``):

* ``MovingMarker``: the paper scenario's bottle seen from the pre-grasp distance while the
  camera sways sideways, so the green marker moves across the image; rendered once with
  pixel noise (every frame differs, as a real sensor's) and looped;
* ``TruthFollower``: the view from the simulator's true tool pose (``truth/state`` over
  Zenoh), rendered for every frame: the world stand-in for closing the servo loop through
  the bridge.

Run as its own process: ``python -m services.camera.emulator --dir DIR [--size 320x240]
[--fps 30] [--follow-truth --scenario FILE]``. Prints ``READY <pattern>``, then reads
commands on stdin: ``freeze`` / ``unfreeze`` (the same image again and again), ``drop N``
(N frame periods without a frame), ``garbage N`` (N frames of the wrong size, a grey image,
pure noise), ``stop`` / ``resume``, ``stats``, ``quit``.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from shared import robot
from shared.emulation import ThreadedEmulator, serve_fault_commands
from shared.scenario import DEFAULT_SCENARIO, load_scenario

PATTERN = "frame_%06d.bmp"
KEEP = 8  # images left on disk behind the newest


def scaled_camera_matrix(width: int, height: int) -> np.ndarray:
    """The simulator's intrinsics at another image size (same field of view)."""
    K = robot.camera_matrix()
    K[0, :] *= width / robot.CAMERA_WIDTH
    K[1, :] *= height / robot.CAMERA_HEIGHT
    return K


def _model(width: int, height: int):
    from sim.camera import CameraModel

    return CameraModel(scaled_camera_matrix(width, height), width, height)


class MovingMarker:
    """A looped, pre-rendered sequence: the bottle's marker sways across the image."""

    def __init__(self, width: int = 320, height: int = 240, frames: int = 40, sway: float = 0.04, seed: int = 1):
        from shared.marker_geometry import (
            marker_centre,
            pregrasp_tool_pose,
        )
        from sim.camera import render_camera

        sc = load_scenario(DEFAULT_SCENARIO)
        bottle = sc.object(sc.tasks[0].pick)
        goal = pregrasp_tool_pose(marker_centre(bottle.position, bottle.height), 0.0)
        rng = np.random.default_rng(seed)
        model = _model(width, height)
        self.frames = []
        for i in range(frames):
            T = goal.copy()
            T[:3, 3] += goal[:3, :3] @ np.array([sway * math.sin(2 * math.pi * i / frames), 0.0, -0.05])
            self.frames.append(render_camera(sc, {}, T @ robot.camera_in_tool(), rng, model=model))
        self._i = 0

    def next_frame(self) -> np.ndarray:
        frame = self.frames[self._i % len(self.frames)]
        self._i += 1
        return frame


class TruthFollower:
    """Renders the scenario from the latest ``truth/state`` (tool pose, objects) on a Zenoh bus."""

    def __init__(self, bus, scenario_path: str | None, width: int = 320, height: int = 240, seed: int = 2):
        from sim.camera import render_camera

        self.render = render_camera
        self.scenario = load_scenario(scenario_path or DEFAULT_SCENARIO)
        self.model = _model(width, height)
        self.rng = np.random.default_rng(seed)
        self.truth: dict | None = None
        bus.subscribe("truth/state", self._on_truth)

    def _on_truth(self, _key, msg: dict) -> None:
        self.truth = msg  # one reference assignment; rendering happens on the emulator's thread

    def next_frame(self) -> np.ndarray | None:
        truth = self.truth
        if truth is None:
            return None
        T_tool = np.asarray(truth["tool_pose"], dtype=float).reshape(4, 4)
        objects = {k: np.asarray(v, dtype=float) for k, v in (truth.get("objects") or {}).items()}
        return self.render(self.scenario, objects, T_tool @ robot.camera_in_tool(), self.rng, model=self.model)


class TickedTruthFollower(TruthFollower):
    """Lockstep: one frame for every ``truth/state``, numbered by its tick (the bridge's ``--sequence-ticks``)."""

    ticked = True

    def __init__(self, bus, scenario_path: str | None, width: int = 320, height: int = 240, seed: int = 2):
        self._queue: queue.Queue[dict] = queue.Queue()
        super().__init__(bus, scenario_path, width, height, seed)

    def _on_truth(self, _key, msg: dict) -> None:
        self._queue.put(msg)  # every tick, in order: a queue, not the latest only

    def next_ticked(self, timeout: float) -> tuple[int, np.ndarray] | None:
        try:
            truth = self._queue.get(timeout=timeout)
        except queue.Empty:
            return None
        self.truth = truth
        frame = self.next_frame()
        return None if frame is None or truth.get("tick") is None else (int(truth["tick"]), frame)


class CameraEmulator(ThreadedEmulator):
    thread_name = "camera-emulator"

    def __init__(self, directory: Path, source, fps: float = 30.0, stamp_index: bool = False) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.source = source
        self.fps = fps
        self.stamp_index = stamp_index  # write the frame index into the first pixels (benchmarks)
        self.index = 0
        self.frozen: np.ndarray | None = None
        self.freeze = False
        self.drop = 0
        self.garbage = 0
        self.stopped = False
        self.written_at: dict[int, float] = {}  # index -> time.time() when the file was complete
        self._lock = threading.Lock()
        self._rng = np.random.default_rng(99)
        self._stop = threading.Event()
        self._thread = None

    @property
    def pattern(self) -> str:
        return str(self.directory / PATTERN)

    def inject(self, command: str) -> None:
        parts = command.split()
        if not parts:
            raise ValueError("empty command")
        with self._lock:
            if parts == ["freeze"]:
                self.freeze = True
            elif parts == ["unfreeze"]:
                self.freeze, self.frozen = False, None
            elif parts[0] == "drop" and len(parts) == 2:
                self.drop += int(parts[1])
            elif parts[0] == "garbage" and len(parts) == 2:
                self.garbage += int(parts[1])
            elif parts == ["stop"]:
                self.stopped = True
            elif parts == ["resume"]:
                self.stopped = False
            else:
                raise ValueError(f"unknown fault command {command!r}")

    def stats(self) -> dict:
        with self._lock:
            return {"frames": self.index, "freeze": self.freeze, "stopped": self.stopped}

    def _garbage_frame(self, like: np.ndarray, k: int) -> np.ndarray:
        h, w = like.shape[:2]
        kind = k % 3
        if kind == 0:
            return cv2.resize(like, (w // 2 + 7, h // 2))  # wrong size and aspect ratio
        if kind == 1:
            return cv2.cvtColor(like, cv2.COLOR_BGR2GRAY)  # one channel (BMP keeps it grey)
        return self._rng.integers(0, 256, like.shape, dtype=np.uint8)  # noise: no marker in it

    def _frame_period(self, ticked: tuple[int, np.ndarray] | None = None) -> bool:
        """Produce one frame period's output (``ticked``: the frame of a tick); True if a file was written."""
        with self._lock:
            if ticked is not None:
                self.index = ticked[0]
            if self.stopped:
                return False
            if self.drop:
                self.drop -= 1
                return False
            freeze, garbage = self.freeze, self.garbage
            if garbage:
                self.garbage -= 1
        if freeze and self.frozen is not None:
            frame = self.frozen  # the very same bytes again
        else:
            frame = ticked[1] if ticked is not None else self.source.next_frame()
            if frame is None:
                return False
            if garbage:
                frame = self._garbage_frame(frame, garbage)
            elif self.stamp_index:
                frame = frame.copy()
                frame[0, :8, 0] = np.frombuffer(int(self.index).to_bytes(8, "little"), dtype=np.uint8)
            if freeze:
                self.frozen = frame
        index = self.index  # only this thread moves it
        tmp = self.directory / f".tmp_{index}.bmp"
        cv2.imwrite(str(tmp), frame)
        os.replace(tmp, self.directory / (PATTERN % index))
        with self._lock:
            self.written_at[index] = time.time()
            old = self.directory / (PATTERN % (index - KEEP))
            self.index = index + 1
        old.unlink(missing_ok=True)
        return True

    def prime(self, n: int = 2) -> None:
        """Write ``n`` frames now, before start(): a reader can open the sequence at once."""
        for _ in range(n):
            self._frame_period()

    def _run(self) -> None:
        if getattr(self.source, "ticked", False):
            while not self._stop.is_set():
                ticked = self.source.next_ticked(timeout=0.1)
                if ticked is not None:
                    self._frame_period(ticked)
            return
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._frame_period()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()  # rendering fell behind: do not burst
            elif delay > 0:
                self._stop.wait(delay)


def read_stamped_index(image: np.ndarray) -> int:
    """The frame index ``stamp_index`` wrote into the first pixels."""
    return int.from_bytes(bytes(image[0, :8, 0]), "little")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="camera emulator: a live image sequence for VideoCapture")
    parser.add_argument("--dir", required=True, help="directory the frames are written to")
    parser.add_argument("--size", default="320x240", help="WxH of the frames")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--follow-truth", action="store_true",
                        help="render the view of truth/state (Zenoh; ZENOH_CONNECT, MOBMAN_ROBOT) instead of a loop")
    parser.add_argument("--scenario", default=None, help="scenario file rendered with --follow-truth")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    if args.follow_truth:
        from shared.bus import Bus, BusSettings

        endpoints = [e for e in os.environ.get("ZENOH_CONNECT", "").split(",") if e]
        settings = BusSettings(robot=os.environ.get("MOBMAN_ROBOT", "mm1"), mode="client" if endpoints else "peer",
                               connect=endpoints)
        with Bus(settings, name="camera_emulator") as bus:
            source = TruthFollower(bus, args.scenario, width, height)
            with CameraEmulator(Path(args.dir), source, args.fps) as emu:
                return serve_fault_commands(emu, emu.pattern)
    with CameraEmulator(Path(args.dir), MovingMarker(width, height), args.fps) as emu:
        return serve_fault_commands(emu, emu.pattern)


if __name__ == "__main__":
    sys.exit(main())
