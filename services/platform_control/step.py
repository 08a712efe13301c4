"""The per-tick step of platform control: a plain function (state, inputs) -> (state, outputs).

No network, no clock: ``control_step`` is unit-tested directly; ``service.py`` wires it to the
runtime. Per tick:

1. Safety gate. Any stale or missing input, a NaN anywhere, ``stop`` in the plan, or no
   platform target -> the command ramps to zero (``A_MAX``, ``YAW_ACC_MAX``), never a jump.
   Motion resumes only on a tick where every input is fresh and finite.
2. Obstacles from the scan (``obstacles.py``), the platform dynamics (Eq. 8–21,
   ``shared.dynamics.platform_step``), wheel speeds (Eq. 9–12).
3. Eq. 1: the motion is scaled by |w_mobile|.
4. Hard limits on the command: speed <= V_MAX, |yaw rate| <= YAW_RATE_MAX, acceleration <= A_MAX,
   yaw acceleration <= YAW_ACC_MAX, and a braking guard: the speed never exceeds
   sqrt(2 A_MAX s), s the straight travel before the footprint, grown by stop_margin, would
   touch a scan point (``travel_to_contact``), so the robot can always stop before touching.
   The laser sits ahead of the platform origin and sees the front 180 degrees, so a point beside
   the front half of the footprint drops out of view while it can still be hit; the guard
   therefore also uses points it saw that are now out of view (``update_blind_memory``), for
   ``blind_memory_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from services.platform_control.exceptions import ScanError
from services.platform_control.obstacles import despeckle, scan_to_obstacles
from shared import keys, robot
from shared.dynamics import (
    PlatformParams,
    PlatformState,
    arrival,
    fuse_platform_motion,
    initial_platform_state,
    mobile_scale,
    platform_step,
    wheel_speeds,
)
from shared.dynamics.exceptions import DynamicsError

INPUT_KEYS = (keys.POSE, keys.SCAN, keys.PLAN, keys.WEIGHTS)


@dataclass(frozen=True)
class ControlSettings:
    """Parameters of the step beyond the paper's (those are in ``params``)."""

    params: PlatformParams = field(default_factory=PlatformParams)
    sector_width: float = math.radians(5.0)  # rad, beams per obstacle (obstacles.py)
    stop_margin: float = 0.05  # m, clearance the braking guard keeps in reserve
    blind_memory_s: float = 20.0  # s, how long the guard remembers a point that left the laser's view
    blind_memory_range: float = 1.0  # m from the platform origin; farther points cannot be hit soon
    a_max: float = robot.A_MAX  # m/s^2
    yaw_acc_max: float = robot.YAW_ACC_MAX  # rad/s^2
    v_max: float = robot.V_MAX  # m/s
    yaw_rate_max: float = robot.YAW_RATE_MAX  # rad/s


class ControlState(NamedTuple):
    """dyn: the dynamics' own state (v, weights); v_out, yaw_out: the last command [m/s, rad/s];
    blind: (K, 3) world x, y [m] and age [s] of recent scan points near the platform, for the
    guard once they are out of the laser's view (``update_blind_memory``)."""

    dyn: PlatformState
    v_out: float
    yaw_out: float
    blind: np.ndarray
    turning: bool = False  # turning in place to face the object at the target (shared/dynamics/arrival.py)


def initial_state() -> ControlState:
    return ControlState(initial_platform_state(), 0.0, 0.0, np.zeros((0, 3)))


BLIND_MEMORY_MAX = 4000  # points; a bound on what blind_memory_s of 20 Hz scans can leave behind


def update_blind_memory(memory: np.ndarray, seen: np.ndarray, pose: tuple[float, float, float],
                        dt: float, s: ControlSettings) -> tuple[np.ndarray, np.ndarray]:
    """(blind, memory) after this tick.

    blind (K, 2): the remembered points now out of the laser's view, in the platform frame
    (x ahead, y left) for the guard. memory (M, 3): world x, y and age of those plus this scan's
    points ``seen`` (N, 2, platform frame), to carry on. A remembered point still in view is
    dropped: this scan says what is there now. Only points near the platform and younger than
    blind_memory_s are kept.
    """
    x, y, theta = pose
    c, si = math.cos(theta), math.sin(theta)
    old = memory + np.array([0.0, 0.0, dt])
    dx, dy = old[:, 0] - x, old[:, 1] - y
    fx, fy = c * dx + si * dy, -si * dx + c * dy  # platform frame
    out_of_view = fx <= robot.LASER_MOUNT[0]  # behind the laser: outside its front half-plane
    keep = out_of_view & (np.hypot(fx, fy) < s.blind_memory_range) & (old[:, 2] <= s.blind_memory_s)
    near = seen[np.hypot(seen[:, 0], seen[:, 1]) < s.blind_memory_range]
    fresh = np.column_stack([x + c * near[:, 0] - si * near[:, 1], y + si * near[:, 0] + c * near[:, 1],
                             np.zeros(len(near))])
    return np.column_stack([fx[keep], fy[keep]]), np.vstack([old[keep], fresh])[-BLIND_MEMORY_MAX:]


class TickInputs(NamedTuple):
    """Latest validated messages (or None) and the keys that are stale this tick."""

    pose: dict | None
    scan: dict | None
    plan: dict | None
    weights: dict | None
    stale: tuple[str, ...] = ()


class TickResult(NamedTuple):
    """state: next ControlState; wheels: the ``cmd/wheels`` payload; telemetry: numbers to plot;
    mode: "run", or why the platform is ramping to a stop ("stale", "nan", "invalid" (empty scan),
    "stop", "no_target", "untracked" (state/pose.tracking false), "error")."""

    state: ControlState
    wheels: dict
    telemetry: dict
    mode: str


def _ramp(current: float, desired: float, max_step: float) -> float:
    return current + min(max_step, max(-max_step, desired - current))


def _command(state: ControlState, v_des: float, yaw_des: float, dt: float, s: ControlSettings) -> tuple[float, float]:
    """Rate- and magnitude-limited command towards (v_des, yaw_des)."""
    v_des = min(s.v_max, max(-s.v_max, v_des))
    yaw_des = min(s.yaw_rate_max, max(-s.yaw_rate_max, yaw_des))
    return _ramp(state.v_out, v_des, s.a_max * dt), _ramp(state.yaw_out, yaw_des, s.yaw_acc_max * dt)


def travel_to_contact(ahead: np.ndarray, side: np.ndarray, radius: float) -> float:
    """Forward travel [m] until a footprint circle of ``radius`` touches the nearest obstacle point.

    Points (ahead, side) in the platform frame, from its origin: driving straight, the circle
    meets one when ahead - sqrt(radius^2 - side^2) is travelled, if |side| < radius and the point
    is ahead. A point already inside the circle and ahead gives 0; points beside the swept band or
    behind never stop forward motion. inf when nothing is hit.
    """
    ahead, side = np.asarray(ahead, dtype=float), np.asarray(side, dtype=float)
    hit = (np.abs(side) < radius) & (ahead > 0.0)
    if not hit.any():
        return math.inf
    s = ahead[hit] - np.sqrt(radius ** 2 - side[hit] ** 2)
    return max(float(s.min()), 0.0)


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) for v in values)


def _gate(inputs: TickInputs) -> str | None:
    """Why the platform must stop this tick, or None when it may move."""
    if inputs.stale or any(m is None for m in (inputs.pose, inputs.scan, inputs.plan, inputs.weights)):
        return "stale"
    pose, plan, weights, scan = inputs.pose, inputs.plan, inputs.weights, inputs.scan
    if not _finite(pose["x"], pose["y"], pose["theta"], weights["w_mobile"]):
        return "nan"
    if pose.get("tracking") is False:
        return "untracked"  # localization does not trust its pose: driving on it could hit what the map has
    ranges = np.asarray(scan["ranges"], dtype=float)
    if not np.isfinite(ranges).all():
        return "nan"
    if ranges.size == 0:
        return "invalid"  # a scan without beams says nothing about what is in front
    target = plan.get("platform_target")
    if target is not None and not np.isfinite(np.asarray(target, dtype=float)).all():
        return "nan"
    if plan.get("stop"):
        return "stop"
    if target is None:
        return "no_target"
    return None


def _stop(state: ControlState, dt: float, s: ControlSettings, mode: str) -> TickResult:
    v_out, yaw_out = _command(state, 0.0, 0.0, dt, s)
    u_left, u_right = wheel_speeds(yaw_out, v_out)
    # the dynamics restart from the speed actually commanded, so resuming is smooth
    dyn = PlatformState(max(0.0, v_out), state.dyn.w)
    telemetry = {"mode": mode, "v_cmd": v_out, "yaw_cmd": yaw_out,
                 "w_tar": float(state.dyn.w[0]), "w_obs": float(state.dyn.w[1])}
    return TickResult(ControlState(dyn, v_out, yaw_out, state.blind), {"u_left": u_left, "u_right": u_right},
                      telemetry, mode)


def control_step(state: ControlState, inputs: TickInputs, dt: float, s: ControlSettings,
                 rng: np.random.Generator | None = None, guide=None) -> TickResult:
    """One control tick (see module docstring). Never raises on bad data: it stops instead.

    ``guide`` (``route.Guide``, optional): the route layer's psi_tar and d_tar in place of the
    straight line to the target, and during a recovery its motion in place of the dynamics'.
    """
    if not (_finite(dt) and dt > 0.0):
        return _stop(state, 1e-3, s, "error")
    reason = _gate(inputs)
    if reason is None and guide is not None and guide.stop:
        reason = "route_" + guide.status  # unreachable, or waiting for a way to open
    if reason is not None:
        return _stop(state, dt, s, reason)
    pose, scan = inputs.pose, inputs.scan
    x, y, theta = float(pose["x"]), float(pose["y"]), float(pose["theta"])
    tx, ty = (float(c) for c in np.asarray(inputs.plan["platform_target"], dtype=float))
    d_tar = math.hypot(tx - x, ty - y)
    psi_tar = psi_point = math.atan2(ty - y, tx - x)  # the direction to the target point itself
    d_final = d_tar
    if guide is not None:
        psi_tar, d_tar = guide.psi_tar, guide.d_tar
    # Eq. 13-14 on arrival: turn in place to face the object (the arm is in front), shared/dynamics/arrival.py
    psi_tar, arriving = arrival.arrival_target(psi_tar, d_final, inputs.plan.get("platform_heading"), state.turning, theta)
    turn = arriving == "turn"
    try:
        # speckles (dust, reflections, mixed pixels) are no obstacles, and must not be remembered as one
        ranges = despeckle(np.asarray(scan["ranges"], dtype=float), float(scan["range_max"]))
        obs = scan_to_obstacles(ranges, scan["angle_min"], scan["angle_increment"], scan["range_max"],
                                theta, s.sector_width)
        res = platform_step(state.dyn, theta, psi_tar, d_tar, True, obs.d, obs.psi, dt, s.params, rng)
    except (ScanError, DynamicsError):
        return _stop(state, dt, s, "error")

    w_mobile = mobile_scale(float(inputs.weights["w_mobile"]))
    v_des, yaw_des = fuse_platform_motion(w_mobile, res.v, res.phi_dot)  # Eq. 1
    if guide is not None and guide.motion is not None:
        v_des, yaw_des = fuse_platform_motion(w_mobile, *guide.motion)  # a recovery: back off, rotate
    elif arriving != "none":
        # at the stand point: Eq. 13 alone toward the facing heading, in place while far off it
        # (a round base turning on the spot meets nothing)
        # facing it, the paper's speed only as far as it brings the base toward its point (the
        # projection: a base that drove along the heading past a point beside it left the zone,
        # turned back toward the point, and went round again)
        v_face = 0.0 if turn else max(0.0, res.v * math.cos(psi_point - theta))
        v_des, yaw_des = fuse_platform_motion(w_mobile, v_face, arrival.turn_rate(theta, psi_tar, s.params))
    r_obs = robot.FOOTPRINT_RADIUS + obs.d
    seen = np.column_stack([r_obs * np.cos(obs.bearing), r_obs * np.sin(obs.bearing)])  # platform frame
    blind, memory = update_blind_memory(state.blind, seen, (x, y, theta), dt, s)
    guard = np.vstack([seen, blind])
    travel = travel_to_contact(guard[:, 0], guard[:, 1], robot.FOOTPRINT_RADIUS + s.stop_margin)
    v_safe = math.sqrt(2.0 * s.a_max * travel) if math.isfinite(travel) else math.inf
    v_des = min(v_des, v_safe)
    v_out, yaw_out = _command(state, v_des, yaw_des, dt, s)
    u_left, u_right = wheel_speeds(yaw_out, v_out)  # Eq. 9-12 of the limited, Eq. 1-scaled motion

    d_min = float(obs.d.min()) if obs.d.size else -1.0
    telemetry = {
        "mode": "run", "w_tar": float(res.w[0]), "w_obs": float(res.w[1]),
        "alpha_tar": float(res.alpha[0]), "alpha_obs": float(res.alpha[1]),
        "gamma_tar_obs": float(res.gamma[0, 1]), "gamma_obs_tar": float(res.gamma[1, 0]),
        "rho": res.rho, "phi": theta, "phi_dot": res.phi_dot, "v": res.v, "psi_tar": psi_tar, "d_tar": d_tar,
        "n_obstacles": int(obs.d.size), "d_obs_min": d_min, "w_mobile": w_mobile,
        "v_cmd": v_out, "yaw_cmd": yaw_out, "v_safe": v_safe if math.isfinite(v_safe) else -1.0,
        "n_blind": len(blind),
    }
    dyn = res.state if guide is None or guide.motion is None else PlatformState(max(0.0, v_out), res.state.w)
    if guide is not None:
        telemetry["route_status"] = guide.status
    telemetry["turning"] = turn
    return TickResult(ControlState(dyn, v_out, yaw_out, memory, turn), {"u_left": u_left, "u_right": u_right},
                      telemetry, "run")
