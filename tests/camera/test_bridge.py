"""The camera bridge's capture loop on a live image sequence written by the emulator (real OpenCV)."""

import threading

import numpy as np
import pytest

from services.camera.bridge import (
    CameraBridge,
    CameraSettings,
    check_frame,
    newest_in_sequence,
    source_kind,
)
from services.camera.calibration import default_calibration
from services.camera.emulator import CameraEmulator, MovingMarker, read_stamped_index
from services.camera.exceptions import BadFrame, CameraError
from services.perception.detect import detect_marker
from shared import codec, messages
from tests.conftest import wait_until


def valid(frame: dict) -> dict:
    """The frame as a subscriber gets it: through the codec, then the schema check."""
    return messages.validate("sensor/camera", codec.decode(codec.encode({**frame, "stamp": 0.0, "seq": 0})))


@pytest.fixture(scope="module")
def marker_sequence():
    return MovingMarker(320, 240, frames=12)


class Running:
    def __init__(self, directory, source, fps=30.0, **settings):
        self.frames: list[dict] = []
        self.emu = CameraEmulator(directory, source, fps=fps, stamp_index=True)
        self.bridge = CameraBridge(CameraSettings(source=self.emu.pattern, **settings), default_calibration(),
                                   self.frames.append)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.run, args=(self.stop,), daemon=True)

    def __enter__(self):
        self.emu.start()
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5)
        self.emu.close()


def test_frames_arrive_in_the_simulators_schema_and_show_the_marker(tmp_path, marker_sequence):
    with Running(tmp_path, marker_sequence) as r:
        wait_until(lambda: len(r.frames) >= 10, 10, what="10 frames")
        assert not r.bridge.stalled
    msg = valid(r.frames[-1])
    assert msg["image"].shape == (240, 320, 3) and np.allclose(msg["K"], default_calibration().K)
    indices = [read_stamped_index(valid(f)["image"]) for f in r.frames]
    assert indices == sorted(indices) and len(set(indices)) == len(indices)  # in order, none twice
    seen = [detect_marker(valid(f)["image"]) for f in r.frames[-5:]]
    assert all(d.visible for d in seen)
    us = {round(d.u) for d in seen}
    assert len(us) > 1  # the marker moves


def test_a_frozen_camera_is_not_published_and_shows_as_stalled(tmp_path, marker_sequence):
    with Running(tmp_path, marker_sequence, frame_timeout=0.3) as r:
        wait_until(lambda: len(r.frames) >= 3, 10, what="frames")
        r.emu.inject("freeze")
        wait_until(lambda: r.bridge.stalled, 3, what="stalled")
        n = len(r.frames)
        wait_until(lambda: r.bridge.counters["frozen_frames"] >= 10, 3, what="frozen frames counted")
        assert len(r.frames) <= n + 1
        r.emu.inject("unfreeze")
        wait_until(lambda: not r.bridge.stalled and len(r.frames) > n + 2, 5, what="fresh again")
        assert r.bridge.counters["stalls"] >= 1


def test_dropped_frames_and_garbage_are_survived(tmp_path, marker_sequence):
    with Running(tmp_path, marker_sequence, frame_timeout=0.3) as r:
        wait_until(lambda: len(r.frames) >= 3, 10, what="frames")
        r.emu.inject("garbage 6")
        wait_until(lambda: r.bridge.counters["bad_frames"] >= 4, 5, what="bad frames")
        r.emu.inject("drop 30")  # 1 s without frames
        wait_until(lambda: r.bridge.stalled, 3, what="stalled during the drop")
        n = len(r.frames)
        wait_until(lambda: len(r.frames) > n + 3 and not r.bridge.stalled, 8, what="frames after the drop")
    # 2 wrong-size + 2 grey frames dropped (a reopen after the drop may read the last of them again);
    # the 2 noise frames are valid images and go out: perception finds no marker in them.
    assert 4 <= r.bridge.counters["bad_frames"] <= 6


def test_a_missing_source_is_retried_not_fatal(tmp_path):
    bridge = CameraBridge(CameraSettings(source=str(tmp_path / "none_%06d.bmp")), default_calibration(), lambda m: None)
    stop = threading.Event()
    t = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    t.start()
    wait_until(lambda: bridge.counters["open_failures"] >= 2, 3, what="retries")
    stop.set()
    t.join(3)
    assert bridge.stalled


def test_frame_checks_and_source_kinds(tmp_path):
    with pytest.raises(BadFrame):
        check_frame(np.zeros((4, 4), np.uint8))
    with pytest.raises(BadFrame):
        check_frame(np.zeros((4, 4, 3), np.float32))
    assert [source_kind(s) for s in ("0", "firewire:0", "v4l2src ! appsink", "a/f_%04d.png", "run.avi")] == [
        "device", "firewire", "gstreamer", "sequence", "file"]
    for i in (3, 12, 7):
        (tmp_path / f"f_{i:04d}.png").write_bytes(b"x")
    assert newest_in_sequence(str(tmp_path / "f_%04d.png")).name == "f_0012.png"
    assert newest_in_sequence(str(tmp_path / "f_%04d.png"), back=1).name == "f_0007.png"
    with pytest.raises(CameraError):
        newest_in_sequence(str(tmp_path / "g_%04d.png"))


def test_capture_latency_is_checked():
    import argparse

    from services.camera.service import add_arguments, device_settings
    from shared.exceptions import SettingsError

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert device_settings(parser.parse_args(["--capture-latency", "0.04"])).capture_latency == 0.04
    for bad in ("-0.1", "9", "nan"):
        with pytest.raises(SettingsError, match="capture-latency"):
            device_settings(parser.parse_args(["--capture-latency", bad]))


def test_the_rate_limit_skips_frames_but_a_ticked_sequence_publishes_every_one(marker_sequence):
    # 40 distinct frames 1 ms apart: at 30 Hz the bridge publishes 2 (at 0 and 17 ms); with every_frame
    # (--sequence-ticks, where each image is a lockstep tick someone waits for) it publishes all 40.
    frames = [marker_sequence.next_frame() for _ in range(12)]
    for every_frame, expected in ((False, 2), (True, 40)):
        out: list[dict] = []
        bridge = CameraBridge(CameraSettings(source="x_%04d.bmp", every_frame=every_frame), default_calibration(),
                              out.append)
        for k in range(40):
            image = frames[k % len(frames)].copy()
            image[0, 0, 0] = k  # distinct bytes: not a frozen frame
            bridge.handle_frame(image, now=100.0 + 0.001 * k)
        assert len(out) == expected, (every_frame, len(out), bridge.counters)
        assert bridge.counters["rate_skipped"] == 40 - expected
