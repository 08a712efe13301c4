"""The dynamical-systems library of the paper (Ellekilde & Christensen): pure math, no I/O.

Modules and their equations:

* ``competitive`` — Eq. 3: ``integrate_competition``, ``competitive_rates``.
* ``toplevel`` — Eq. 1–2, 4–7: ``toplevel_competition``, ``fuse_platform_motion``, ``fuse_joint_velocities``.
* ``platform`` — Eq. 8–21: ``platform_step`` (one tick), the single terms, ``wheel_speeds``,
  ``body_velocity``.
* ``tool`` — Eq. 22–32: ``tool_step`` (one tick), the single terms.
* ``retract`` — Eq. 33: ``retract_velocity``.
* ``params`` — ``TopLevelParams``, ``PlatformParams``, ``ToolParams``, ``CompetitionParams``.
"""

from shared.dynamics.competitive import competitive_rates, integrate_competition
from shared.dynamics.exceptions import DynamicsError, ParameterError, ShapeError
from shared.dynamics.params import (
    CompetitionParams,
    PlatformParams,
    ToolParams,
    TopLevelParams,
)
from shared.dynamics.platform import (
    PlatformResult,
    PlatformState,
    body_velocity,
    initial_platform_state,
    platform_step,
    wheel_speeds,
)
from shared.dynamics.retract import retract_velocity
from shared.dynamics.tool import ToolResult, tool_step
from shared.dynamics.toplevel import (
    ACQUISITION,
    MOBILE,
    RETRACT,
    TopLevelCompetition,
    fuse_joint_velocities,
    fuse_platform_motion,
    mobile_scale,
    toplevel_competition,
)

__all__ = [
    "ACQUISITION", "MOBILE", "RETRACT",
    "CompetitionParams", "DynamicsError", "ParameterError", "PlatformParams", "PlatformResult",
    "PlatformState", "ShapeError", "ToolParams", "ToolResult", "TopLevelCompetition", "TopLevelParams",
    "body_velocity", "competitive_rates", "fuse_joint_velocities", "fuse_platform_motion", "mobile_scale", "initial_platform_state",
    "integrate_competition", "platform_step", "retract_velocity", "tool_step", "toplevel_competition",
    "wheel_speeds",
]
