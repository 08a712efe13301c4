"""Named errors of the shared library."""

from __future__ import annotations


class MobmanError(Exception):
    """Base of every error this project raises on purpose."""


class DecodeError(MobmanError):
    """A payload is not a msgpack map."""

    reason = "undecodable"


class MessageError(MobmanError):
    """A decoded message does not match the schema of its key.

    ``reason`` is a short, stable label used to count drops
    (``missing_field``, ``wrong_type``, ``wrong_shape``, ``not_finite``,
    ``out_of_range``, ``too_large``, ``unknown_key``); the message says which field and why.
    """

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class SettingsError(MobmanError):
    """A setting (config file, environment variable, option) is invalid."""


class ScanError(MobmanError, ValueError):
    """A laser scan that cannot be used (non-finite ranges, bad geometry, too few points): what was expected, what came."""


class GeometryError(MobmanError, ValueError):
    """A pose or object that makes the marker geometry undefined (camera inside the object, behind the camera)."""
