"""Camera calibration: the file the bridge reads, and OpenCV's chessboard calibration. Pure (files aside).

The file is OpenCV ``FileStorage`` YAML (``cv2.FileStorage``), the layout OpenCV's own
calibration sample writes: ``image_width``, ``image_height``, ``camera_matrix`` (3x3),
``distortion_coefficients`` (1x5: k1 k2 p1 p2 k3) and ``rms_reprojection_error`` (px).
The bridge undistorts every frame with it and publishes the pinhole matrix of the
undistorted image as ``sensor/camera.K``, which perception uses; an image size other than
the calibrated one scales the matrix (a resize keeps the distortion model in normalised
coordinates, a crop would not: calibrate at the size you run).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from services.camera.exceptions import CalibrationError
from shared import robot


@dataclass(frozen=True)
class Calibration:
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,)
    rms: float = 0.0  # px, reprojection error of the calibration (0: not measured)

    def scaled(self, width: int, height: int) -> Calibration:
        """The same camera at another image size (a resize, not a crop)."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        if abs(sx - sy) > 0.01:
            raise CalibrationError(f"calibrated at {self.width}x{self.height}; {width}x{height} has another aspect ratio")
        K = self.K.copy()
        K[0, :] *= sx
        K[1, :] *= sy
        return Calibration(width, height, K, self.dist.copy(), self.rms)

    @property
    def distorted(self) -> bool:
        return bool(np.any(np.abs(self.dist) > 1e-9))


def default_calibration() -> Calibration:
    """The simulator's camera (``shared.robot.camera_matrix``), no distortion: for an uncalibrated start."""
    return Calibration(robot.CAMERA_WIDTH, robot.CAMERA_HEIGHT, robot.camera_matrix(), np.zeros(5))


def save_calibration(path: Path, cal: Calibration) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", int(cal.width))
        fs.write("image_height", int(cal.height))
        fs.write("camera_matrix", np.asarray(cal.K, dtype=np.float64))
        fs.write("distortion_coefficients", np.asarray(cal.dist, dtype=np.float64).reshape(1, -1))
        fs.write("rms_reprojection_error", float(cal.rms))
    finally:
        fs.release()


def load_calibration(path: Path) -> Calibration:
    """Read a calibration file. Raises CalibrationError naming what is wrong."""
    if not Path(path).is_file():
        raise CalibrationError(f"calibration file {path} does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise CalibrationError(f"{path}: not an OpenCV YAML/XML file ({exc})") from exc
    try:
        if not fs.isOpened():
            raise CalibrationError(f"{path}: cannot be opened as an OpenCV YAML/XML file")
        width, height = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        rms = fs.getNode("rms_reprojection_error").real()
    finally:
        fs.release()
    if K is None or K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(f"{path}: camera_matrix missing or not a 3x3 matrix with positive focal lengths")
    if width <= 0 or height <= 0:
        raise CalibrationError(f"{path}: image_width/image_height missing")
    dist = np.zeros(5) if dist is None else np.asarray(dist, dtype=float).ravel()
    if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise CalibrationError(f"{path}: distortion_coefficients has {dist.size} values")
    return Calibration(width, height, np.asarray(K, dtype=float), dist, float(rms))


class Undistorter:
    """Remaps frames of a calibrated camera to the pinhole image whose matrix is ``K``."""

    def __init__(self, cal: Calibration) -> None:
        self.cal = cal
        size = (cal.width, cal.height)
        if cal.distorted:
            # alpha 0: every output pixel is a real one (no black border for perception to see)
            self.K, _ = cv2.getOptimalNewCameraMatrix(cal.K, cal.dist, size, 0.0, size)
            self._maps = cv2.initUndistortRectifyMap(cal.K, cal.dist, None, self.K, size, cv2.CV_16SC2)
        else:
            self.K, self._maps = np.asarray(cal.K, dtype=float), None

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        if self._maps is None:
            return frame
        return cv2.remap(frame, self._maps[0], self._maps[1], cv2.INTER_LINEAR)


# --- chessboard calibration ----------------------------------------------------------------
@dataclass(frozen=True)
class CalibrationResult:
    calibration: Calibration
    used: list[str]  # images in which the board was found
    rejected: list[str]  # images without a board
    per_image_error: list[float]  # px, rms per used image


def board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    """Inner corners of a chessboard (cols, rows) in its own plane, metres."""
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    return grid


def find_corners(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    ok, corners = cv2.findChessboardCorners(gray, pattern, None,
                                            cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)


def calibrate_chessboard(images: Iterable[tuple[str, np.ndarray]], pattern: tuple[int, int], square: float,
                         min_views: int = 5, free_k3: bool = False) -> CalibrationResult:
    """OpenCV's chessboard calibration (``cv2.calibrateCamera``) over named BGR or grey images.

    k3 is held at zero unless ``free_k3``: with views that do not reach the image corners a free
    k3 fits the views and bends the model wildly outside them (a wide-angle lens may need it).
    """
    obj = board_points(pattern, square)
    object_points, image_points, used, rejected = [], [], [], []
    size: tuple[int, int] | None = None
    for name, image in images:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if size is None:
            size = (gray.shape[1], gray.shape[0])
        elif (gray.shape[1], gray.shape[0]) != size:
            raise CalibrationError(f"{name} is {gray.shape[1]}x{gray.shape[0]}, the others {size[0]}x{size[1]}")
        corners = find_corners(gray, pattern)
        if corners is None:
            rejected.append(name)
            continue
        object_points.append(obj)
        image_points.append(corners)
        used.append(name)
    if size is None:
        raise CalibrationError("no images")
    if len(used) < min_views:
        raise CalibrationError(f"the {pattern[0]}x{pattern[1]} board was found in {len(used)} images, "
                               f"{min_views} needed ({len(rejected)} without a board)")
    flags = 0 if free_k3 else cv2.CALIB_FIX_K3
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(object_points, image_points, size, None, None, flags=flags)
    errors = []
    for pts, img, r, t in zip(object_points, image_points, rvecs, tvecs):
        proj, _ = cv2.projectPoints(pts, r, t, K, dist)
        diff = proj.reshape(-1, 2) - np.asarray(img).reshape(-1, 2)  # OpenCV 4 gives (N, 1, 2), 5 (N, 2)
        errors.append(float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))))
    return CalibrationResult(Calibration(size[0], size[1], K, dist.ravel(), float(rms)), used, rejected, errors)
