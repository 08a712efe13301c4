"""Named errors of the localization service."""

from __future__ import annotations

from shared.exceptions import MobmanError, ScanError, SettingsError

__all__ = ["LocalizationError", "LocalizationSettingsError", "MapError", "ScanError"]


class LocalizationError(MobmanError):
    """Base class of every localization error."""


class MapError(LocalizationError):
    """The map has no usable lines (e.g. a scenario without walls, or a zero-length wall)."""


class LocalizationSettingsError(LocalizationError, SettingsError):
    """A command-line setting out of range or malformed (e.g. --initial-pose)."""
