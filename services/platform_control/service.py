"""Platform control service shell: wires ``control_step`` to the runtime.

Inputs: ``state/pose``, ``sensor/scan``, ``coord/plan``, ``coord/weights``.
Outputs: ``cmd/wheels`` every tick (zeros while stopped), ``telemetry/platform_control/state``,
and with the route layer on (``--route on``, the default) ``plan/route`` (route.py).
"""

from __future__ import annotations

import logging
import math

from services.platform_control import params as run_params
from services.platform_control.route import RouteFollower, guided_step
from services.platform_control.step import (
    INPUT_KEYS,
    ControlSettings,
    TickInputs,
    control_step,
    initial_state,
)
from shared import keys, processes
from shared.exceptions import SettingsError
from shared.runtime import Input, Service, StepContext

log = logging.getLogger("mobman.platform_control")


class PlatformControl(Service):
    """mobman platform control: heading/speed dynamics (Eq. 8–21), wheels (Eq. 9–12), Eq. 1."""

    name = processes.PLATFORM_CONTROL
    needs_scenario = True  # its walls and static obstacles are the route layer's map
    inputs = {key: Input() for key in INPUT_KEYS}

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--max-age", type=float, default=None,
                            help="realtime: s after which an input is stale (default: 3 control periods)")
        parser.add_argument("--sector-deg", type=float, default=5.0,
                            help="scan beams grouped per obstacle, degrees (default 5)")
        parser.add_argument("--route", choices=("on", "off"), default="on",
                            help="on: the route layer points the heading attractor along a planned route "
                                 "(default); off: the paper's straight target direction (Eq. 13) alone")

    def __init__(self, settings):
        super().__init__(settings)
        args = settings.args
        max_age = getattr(args, "max_age", None)
        sector = getattr(args, "sector_deg", 5.0)
        if max_age is not None and not max_age > 0.0:
            raise SettingsError(f"--max-age {max_age}: must be > 0")
        if not 0.1 <= sector <= 45.0:
            raise SettingsError(f"--sector-deg {sector}: expected 0.1 .. 45")
        self.inputs = {key: Input(max_age=max_age) for key in INPUT_KEYS}
        self.control = ControlSettings(sector_width=math.radians(sector))
        self.state = initial_state()
        self.modes: dict[str, int] = {}
        self.router = None
        if getattr(args, "route", "on") == "on":
            if settings.scenario is None:
                raise SettingsError("--route on needs the map: the run's scenario (--scenario)")
            self.router = RouteFollower(settings.scenario)
        self.last_mode = ""
        self.untracked_stops = 0  # times the platform stopped because the pose was not trusted
        self.last_telemetry: dict = {}

    def _tick_inputs(self, ctx: StepContext) -> TickInputs:
        return TickInputs(ctx.inputs[keys.POSE], ctx.inputs[keys.SCAN], ctx.inputs[keys.PLAN],
                          ctx.inputs[keys.WEIGHTS], tuple(ctx.stale()))

    def step(self, ctx: StepContext) -> dict[str, dict]:
        result = guided_step(self.router, self.state, self._tick_inputs(ctx), ctx.dt, self.control, ctx.rng,
                             ctx.stamp)
        self.state = result.state
        if (result.mode == "untracked") != (self.last_mode == "untracked"):
            log.info("tick %s: %s", ctx.tick, "pose not trusted: ramping to a stop" if result.mode == "untracked"
                     else "pose trusted again: moving")
            if result.mode == "untracked":
                self.untracked_stops += 1
        self.last_mode = result.mode
        self.last_telemetry = result.telemetry
        self.modes[result.mode] = self.modes.get(result.mode, 0) + 1
        # plan/route first: it is on its way before the wheels let the simulator step
        out = {keys.ROUTE: self.router.message()} if self.router is not None else {}
        out.update({keys.CMD_WHEELS: result.wheels, keys.telemetry("platform_control", "state"): result.telemetry})
        return out

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        # step raised (a bug): ramp down as for a stale input
        inputs = TickInputs(None, None, None, None, ("error",))
        result = control_step(self.state, inputs, ctx.dt, self.control)
        self.state = result.state
        return {keys.CMD_WHEELS: result.wheels}

    def param_declarations(self):
        return run_params.PARAMS

    def param_rules(self):
        return run_params.rules()

    def state_message(self) -> dict:
        """φ, v, the weights and competition terms of the last tick (its telemetry), the route's status."""
        state, telemetry = self.state, self.last_telemetry
        out = {"v": float(state.dyn.v), "w_tar": float(state.dyn.w[0]), "w_obs": float(state.dyn.w[1]),
               "v_cmd": float(state.v_out), "yaw_cmd": float(state.yaw_out), "mode": self.last_mode,
               "last_tick": dict(telemetry)}
        if self.router is not None:
            out["route_status"] = self.router.status
        return out

    def health_extra(self) -> dict:
        extra = {"modes": dict(self.modes), "v_cmd": self.state.v_out, "yaw_cmd": self.state.yaw_out,
                 "untracked_stops": self.untracked_stops}
        if self.router is not None:
            extra.update(route_status=self.router.status, recoveries=self.router.recoveries_total,
                         replans=self.router.replans)
        return extra
