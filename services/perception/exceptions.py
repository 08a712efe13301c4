"""Named errors of the perception package."""

from __future__ import annotations


class PerceptionError(ValueError):
    """Base class of perception errors."""


class ImageError(PerceptionError):
    """An image that is not (H, W, 3) uint8, or intrinsics that are not a 3x3 pinhole matrix."""


class GeometryError(PerceptionError):
    """A pose or object that makes the marker geometry undefined (camera inside the object, behind the camera)."""
