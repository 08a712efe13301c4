"""One perception tick as a plain function: camera image -> marker report (no I/O, no clock).

``perceive`` runs the detector and the servo law and decides ``aligned``; ``marker_message``
and ``telemetry_message`` turn the report into the payloads of ``perception/marker`` and
``telemetry/perception/servo``. The service shell (service.py) only wires these to the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .detect import NOT_VISIBLE, Detection, DetectorParams, detect_marker
from .exceptions import ImageError
from .ibvs import (
    DesiredFeatures,
    ServoOutput,
    ServoParams,
    desired_features,
    servo_twist,
)


@dataclass(frozen=True)
class PerceptionConfig:
    """Detector thresholds, servo gains and the alignment tolerances."""

    detector: DetectorParams = field(default_factory=DetectorParams)
    servo: ServoParams = field(default_factory=ServoParams)
    # Aligned: the tool within these of the pre-grasp pose, as estimated from the image. They sit
    # inside what the grasp tolerates (GRIPPER_TOLERANCE 15 mm off the finger axis).
    aligned_lateral: float = 0.003  # m
    aligned_depth: float = 0.005  # m


class MarkerReport(NamedTuple):
    """Everything one tick found: the detection, the servo step (None when not visible), the goal."""

    detection: Detection
    servo: ServoOutput | None
    desired: DesiredFeatures
    aligned: bool
    lateral_error: float  # m, estimated tool offset across the optical axis (0 when not visible)


def validate_intrinsics(K) -> np.ndarray:
    """K as a (3, 3) pinhole matrix with positive focal lengths and last row (0, 0, 1).

    Raises:
        ImageError: anything else (a zero focal length would make every feature infinite).
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ImageError(f"intrinsics must be a finite 3x3 matrix, got shape {K.shape}")
    if not (K[0, 0] > 1e-6 and K[1, 1] > 1e-6) or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ImageError(f"intrinsics are not a pinhole matrix: {K.ravel().tolist()}")
    return K


def perceive(image: np.ndarray, K: np.ndarray, desired: DesiredFeatures, config: PerceptionConfig) -> MarkerReport:
    """Detect the marker and compute the servo twist.

    Raises:
        services.perception.exceptions.ImageError: the image is not (H, W, 3) uint8.
    """
    found = detect_marker(image, config.detector)
    if not found.visible:
        return MarkerReport(found, None, desired, False, 0.0)
    out = servo_twist(found.u, found.v, found.area, desired, K, config.servo, approach=not found.touches_border)
    # The image error as a distance: Z_hat times the normalised image error.
    lateral = out.depth_estimate * math.hypot(out.error_u / K[0, 0], out.error_v / K[1, 1])
    aligned = (not found.touches_border and lateral < config.aligned_lateral
               and abs(out.depth_error) < config.aligned_depth)
    return MarkerReport(found, out, desired, bool(aligned), float(lateral))


def not_visible_report(desired: DesiredFeatures) -> MarkerReport:
    """The report for a tick without a usable image: nothing seen, zero twist."""
    return MarkerReport(NOT_VISIBLE, None, desired, False, 0.0)


def marker_message(report: MarkerReport, object_name: str | None, frame_stamp: float | None = None,
                   max_speed: float | None = None) -> dict:
    """Payload of ``perception/marker``: the public fields plus what the coordinator may use.

    ``offset``, ``gains``, ``max_speed`` and ``frame_stamp`` (the camera frame's own stamp) let the
    arm servo toward the goal this frame saw, compensating the pipeline's latency
    (shared/visual_servo.py); ``twist`` is the same law applied with no latency.
    """
    d, s = report.detection, report.servo
    twist = s.twist if s is not None else np.zeros(3)
    msg = {
        "visible": bool(d.visible),
        "u": float(d.u),
        "v": float(d.v),
        "area": float(d.area),
        "twist": np.asarray(twist, dtype=float),
        "aligned": bool(report.aligned),
        "touches_border": bool(d.touches_border),
        "object": object_name,
        "desired_u": float(report.desired.u),
        "desired_v": float(report.desired.v),
        "desired_area": float(report.desired.area),
        "offset": np.asarray(s.offset if s is not None else np.zeros(3), dtype=float),
    }
    if s is not None:
        msg["gains"] = np.asarray(s.gains, dtype=float)
    if max_speed is not None:
        msg["max_speed"] = float(max_speed)
    if frame_stamp is not None:
        msg["frame_stamp"] = float(frame_stamp)
    return msg


def telemetry_message(report: MarkerReport) -> dict:
    """Payload of ``telemetry/perception/servo``: the error terms behind the twist."""
    d, s = report.detection, report.servo
    return {
        "visible": bool(d.visible),
        "error_u_px": s.error_u if s else 0.0,
        "error_v_px": s.error_v if s else 0.0,
        "error_area": s.error_area if s else 0.0,
        "depth_estimate_m": s.depth_estimate if s else 0.0,
        "depth_error_m": s.depth_error if s else 0.0,
        "lateral_error_m": report.lateral_error,
        "approach": bool(s.approach) if s else False,
        "saturated": bool(s.saturated) if s else False,
        "aligned": bool(report.aligned),
        "candidates": int(d.candidates),
        "rejected": int(d.rejected),
    }


class DesiredCache:
    """Desired features per (object radius, shape, intrinsics): derived once, reused every tick."""

    def __init__(self, standoff: float):
        self.standoff = standoff
        self._cache: dict[tuple, DesiredFeatures] = {}

    def get(self, radius: float, K: np.ndarray, shape: str = "cylinder") -> DesiredFeatures:
        key = (round(float(radius), 6), shape, tuple(np.round(np.asarray(K, dtype=float).ravel(), 6)))
        if key not in self._cache:
            self._cache[key] = desired_features(radius, standoff=self.standoff, K=K, shape=shape)
        return self._cache[key]
