"""Named errors of the camera bridge and its calibration."""

from shared.exceptions import MobmanError


class CameraError(MobmanError):
    """Base of every camera error."""


class CalibrationError(CameraError):
    """A calibration file that cannot be read, or images a calibration cannot be made from."""


class BadFrame(CameraError):
    """A frame the camera delivered that is not an image of the configured size and layout."""
