"""Named errors of the QP inverse kinematics."""

from __future__ import annotations

from shared.exceptions import MobmanError


class IKError(MobmanError):
    """Base class of every error raised by ``shared.ik``."""


class IKInputError(IKError, ValueError):
    """An input to the IK has the wrong shape, is not finite, or a parameter is out of range."""


class IKSolveError(IKError):
    """The QP solver did not return an optimal solution.

    ``status`` is the solver's own status text (or a short reason), ``problem``
    the :class:`~shared.ik.problem.IKProblem` that failed, kept for inspection.
    """

    def __init__(self, message: str, status: str = "", problem=None):
        super().__init__(message)
        self.status = status
        self.problem = problem
