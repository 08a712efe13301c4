"""Named errors of the localization service."""

from __future__ import annotations


class LocalizationError(Exception):
    """Base class of every localization error."""


class MapError(LocalizationError):
    """The map has no usable lines (e.g. a scenario without walls, or a zero-length wall)."""


class ScanError(LocalizationError):
    """A scan that cannot be used: what was expected and what came."""


class SettingsError(LocalizationError):
    """A command-line setting out of range or malformed (e.g. --initial-pose)."""
