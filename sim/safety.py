"""The independent safety layer: what the simulated robot does whatever its commander says.

On the real robot these are the safety laser scanner's protective field (it slows the base
to a stop before anything in front of it) and a collision monitor on the arm; here they act
on the commands the simulator applies, after the schemas and the authority check, so a
wrong or rogue command that got through cannot drive the robot into the map.

* **Base (protective field).** From an exact scan of the laser (its own coarse beams, not the
  published noisy one: a safety scanner has its own evaluation), the free distance ahead of the
  footprint circle; the forward speed is capped so that, braking at ``robot.A_MAX`` after one
  tick of reaction, the base stops ``PROTECTIVE_MARGIN`` before it. The field only looks
  forward, as the laser does (the base does not reverse, Eq. 13).
* **Arm (held clear).** Where the arm would come to rest, braking at its joint acceleration
  limits from its next state under the command, is checked against the map (walls, obstacles,
  floor, the platform body; not the objects it grasps): if that is closer than ``ARM_MARGIN``
  and closer than the arm is now, the command is replaced by zero (the arm brakes to a hold).

Each intervention is counted (``World.counters``: ``safety_platform_slowdowns`` ticks,
``safety_arm_holds`` ticks), reported on ``health/sim`` and in metrics.json (``safety``).
The margins are below what the bundled missions use (the default mission: the platform stops
0.25 m from the table, the arm's links 3.8 cm, the gripper 4.5 mm from the objects), so they
do not act in a normal run.
"""

from __future__ import annotations

import math

import numpy as np

# the maths is shared with the actuator bridges' own safety layer (shared/safety.py)
from shared.safety import ARM_MARGIN, PROTECTIVE_MARGIN, braking_stop, free_distance_ahead, speed_cap

__all__ = ["ARM_MARGIN", "PROTECTIVE_BEAMS", "PROTECTIVE_MARGIN", "braking_stop", "free_distance_ahead",
           "protective_angles", "speed_cap"]

PROTECTIVE_BEAMS = 61  # beams over 180 degrees (3 degrees apart): enough for a 0.8 m footprint at < 8 m


def protective_angles() -> np.ndarray:
    return np.linspace(-math.pi / 2, math.pi / 2, PROTECTIVE_BEAMS)
