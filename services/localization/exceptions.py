"""Named errors of the localization service."""

from __future__ import annotations

from shared.exceptions import MobmanError
from shared.exceptions import SettingsError as SharedSettingsError


class LocalizationError(MobmanError):
    """Base class of every localization error."""


class MapError(LocalizationError):
    """The map has no usable lines (e.g. a scenario without walls, or a zero-length wall)."""


class ScanError(LocalizationError):
    """A scan that cannot be used: what was expected and what came."""


class SettingsError(LocalizationError, SharedSettingsError):
    """A command-line setting out of range or malformed (e.g. --initial-pose)."""
