"""Named errors of the dynamical-systems library."""

from __future__ import annotations

from shared.exceptions import MobmanError


class DynamicsError(MobmanError, ValueError):
    """Base class: an input to a dynamics function is not what it expects."""


class ShapeError(DynamicsError):
    """An array argument has the wrong shape (message says expected and got)."""


class ParameterError(DynamicsError):
    """A parameter set violates a constraint the paper states (e.g. r_limit >= 1)."""
