"""Arriving at a stand point facing the object: the heading the arm needs, added to Eq. 4–6 and Eq. 13.

The paper's platform drives to a point: Eq. 4 switches Mobile off within ``d_threshold_mobile`` of
the target whatever the heading, and the heading attractor (Eq. 13) points at the target, so the
platform arrives facing the way it came. The LWR sits on the front of the base: a robot that
reaches its stand point sideways or backwards (it started next to the table, or the route came
round it) reaches for the object across its own body, and the forearm's clearance term to the
platform body holds the servo a centimetre off for good (household-s2-0002: the object 73° to the
side, "visual servo did not converge" three times), or the pre-grasp is out of reach (household-
s1-0001). Two additions, for the pick's approach only, with no effect far from the stand point or
when the heading is right:

* **Eq. 4–6 with the heading.** On the way the distance of the upper level is d_tar, as in the
  paper. Once the platform has arrived (within 0.1 m, the Mobile threshold, and not pushed 0.25 m
  off since) it is ρ_ψ · max(0, |Δψ| − ψ_tol), Δψ the heading error to the object: the
  platform has not arrived until it also faces the object, and then it has. With ρ_ψ = 2 m/rad and ψ_tol = 0.1 rad
  Mobile stays on until |Δψ| < 8.6° and the arm stays retracted (Retract over Acquisition, Eq. 5–6)
  until |Δψ| < 23°: the base turns with the arm at home, never with the arm out (the first try of
  this, which turned Mobile back on in later phases and at the place, swung a held object into the
  place surface).
* **Eq. 13–14 on arrival.** Within ``radius`` of the target (the Mobile threshold) ψ_tar is the
  facing heading and the platform turns in place by Eq. 13's attractor alone (λ_tar^φ (ψ − φ), its
  slope at the heading without the repellor at 180°, ``turn_rate``), with no
  speed and no obstacle term: a round base turning on the spot meets nothing (stand points keep
  the arm's sweep clear, ``STAND_CLEARANCE``), and the table it is to face would otherwise repel
  it. It keeps turning until it faces the object or is pushed 0.25 m off (a hysteresis: switching
  at one radius made the heading chatter between the two targets).

The place is approached as in the paper (no heading): a turn there would swing the held object.
"""

from __future__ import annotations

import math

from shared.geometry import wrap_angle

HEADING_WEIGHT = 2.0  # m/rad, ρ_ψ: the arm acquires (d < 0.6 m, Eq. 5) only within 23° of facing
HEADING_TOL = 0.1  # rad, ψ_tol: Mobile (d < 0.1 m, Eq. 4) lets go within 8.6° of facing
TURN_RADIUS = 0.10  # m: inside this of its target the platform turns in place to face (d_threshold_mobile)
TURN_LEAVE_RADIUS = 0.25  # m: and keeps turning until pushed this far off (hysteresis: no chattering at 0.1 m)
MIN_FACING_DISTANCE = 0.2  # m: a tool target nearer the stand point than this gives no heading


def wrap(angle: float) -> float:
    """Angle in [-π, π), as a float (``shared.geometry.wrap_angle``)."""
    return float(wrap_angle(angle))


def facing_heading(stand_xy, tool_xy) -> float | None:
    """The platform heading at its stand point that faces the tool target (the object or the
    place); None when either is missing or they are too close to define a direction."""
    if stand_xy is None or tool_xy is None:
        return None
    dx, dy = float(tool_xy[0]) - float(stand_xy[0]), float(tool_xy[1]) - float(stand_xy[1])
    if not (math.isfinite(dx) and math.isfinite(dy)) or math.hypot(dx, dy) < MIN_FACING_DISTANCE:
        return None
    return math.atan2(dy, dx)


def approach_distance(d_tar: float, theta: float, heading: float | None, arrived: bool,
                      weight: float = HEADING_WEIGHT, tol: float = HEADING_TOL) -> float:
    """The distance of Eq. 4–6 in the pick's approach: d_tar on the way; once ``arrived`` (within
    0.1 m, see ``Arrival``) and with a facing heading, weight · max(0, |Δψ| − tol): the heading error
    keeps Mobile on and the arm at home until the platform faces the object, and then the platform
    has arrived (a base that stopped turning 9.9 cm from its stand point would otherwise hold
    Eq. 4 at its threshold, and Mobile would take seconds to let go)."""
    if not arrived or heading is None or not math.isfinite(heading):
        return d_tar
    return weight * max(0.0, abs(wrap(theta - heading)) - tol)


class Arrival:
    """Whether the platform has arrived at its current target: within TURN_RADIUS once, and not
    pushed TURN_LEAVE_RADIUS off since (the same hysteresis as the platform's turn in place)."""

    def __init__(self) -> None:
        self.target: tuple[float, float] | None = None

    def update(self, target_xy, d_tar: float) -> bool:
        key = None if target_xy is None else (round(float(target_xy[0]), 6), round(float(target_xy[1]), 6))
        if key != self.target or d_tar > TURN_LEAVE_RADIUS:
            self.target = None  # a new target, or pushed away: on the way again
        if self.target is None and key is not None and d_tar < TURN_RADIUS:
            self.target = key
        return self.target is not None


def arrival_target(psi_tar: float, d_final: float, heading: float | None, turning: bool, theta: float = 0.0,
                   radius: float = TURN_RADIUS, leave: float = TURN_LEAVE_RADIUS,
                   tol: float = HEADING_TOL) -> tuple[float, str]:
    """Eq. 13's ψ_tar for the platform dynamics and the arrival mode: "none" (the paper's dynamics),
    "face" or "turn".

    Within ``radius`` of the final target (``d_final``), with a facing heading, ψ_tar is the heading
    (the direction to a point a few centimetres away means nothing) and the yaw is Eq. 13's attractor
    alone, without the obstacle term: the table the base is to face would otherwise push the heading
    off it, and the base swung ±1 rad at its stand point. "turn": more than ``tol`` off the heading
    (and, once turning, ``turning``, down to tol/2 and out to ``leave``), the base turns in place;
    "face": within it, the paper's speed is kept, so a base that arrives facing stops as before."""
    if heading is None or not math.isfinite(heading):
        return psi_tar, "none"
    if d_final >= (leave if turning else radius):
        return psi_tar, "none"
    error = abs(wrap(heading - theta))
    return wrap(heading), ("turn" if error > (0.5 * tol if turning else tol) else "face")


def turn_rate(phi: float, heading: float, p) -> float:
    """The yaw rate [rad/s] of turning in place: λ_tar^φ · (heading − φ) wrapped to [−π, π), within the
    platform's yaw-rate limit (``p``: PlatformParams). Eq. 13's attractor λ_tar^φ sin(heading − φ)
    has the same slope at the heading, but its repellor at 180°: a base that arrived facing almost
    exactly away from the object would start turning at λ_tar^φ sin(ε), next to nothing."""
    rate = p.lambda_tar_phi * wrap(heading - phi)
    return max(-p.yaw_rate_max, min(p.yaw_rate_max, rate))
