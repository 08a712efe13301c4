"""The perception service: ``sensor/camera`` -> ``perception/marker`` + ``telemetry/perception/servo``.

A thin shell around ``step.perceive``. The object whose marker is servoed (its radius fixes the
desired area) is the pick object of the coordinator's current task (``coord/plan.task``, taken
with one tick of lag so the loop coordinator -> perception does not wait on itself), or of the
scenario's first task before any plan arrives.
"""

from __future__ import annotations

import logging

from shared import keys, processes
from shared.exceptions import SettingsError
from shared.robot import PREGRASP_STANDOFF, camera_matrix
from shared.runtime import Input, Service, StepContext

from . import params as run_params
from .exceptions import PerceptionError
from .ibvs import ServoParams
from .step import (
    DesiredCache,
    PerceptionConfig,
    marker_message,
    not_visible_report,
    perceive,
    telemetry_message,
    validate_intrinsics,
)

log = logging.getLogger("mobman.perception")

DEFAULT_RADIUS = 0.03  # m, assumed when the scenario has no task (the bundled bottles' radius)


class Perception(Service):
    """Green-marker detection and the 3-DOF image-based visual servo (paper §V-A)."""

    name = "perception"
    needs_scenario = True  # the objects' radii
    inputs = {
        keys.CAMERA: Input(),
        keys.PLAN: Input(lag=1, required=False, producer=processes.COORDINATOR),  # waited for while it runs
    }

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--gain-lateral", type=float, default=ServoParams.gain_lateral, help="1/s, centring gain")
        parser.add_argument("--gain-depth", type=float, default=ServoParams.gain_depth, help="1/s, approach gain")
        parser.add_argument("--max-speed", type=float, default=ServoParams.max_speed, help="m/s, twist norm limit")
        parser.add_argument("--standoff", type=float, default=PREGRASP_STANDOFF,
                            help="m, tool point to the object's axis at the servo goal")

    def __init__(self, settings):
        super().__init__(settings)
        args = settings.args
        self.scenario = settings.scenario
        for name, value in (("gain-lateral", args.gain_lateral), ("gain-depth", args.gain_depth),
                            ("max-speed", args.max_speed), ("standoff", args.standoff)):
            if not value > 0.0:
                raise SettingsError(f"--{name} {value}: must be positive")
        self.config = PerceptionConfig(servo=ServoParams(args.gain_lateral, args.gain_depth, args.max_speed))
        self.desired = DesiredCache(args.standoff)
        self.counts: dict[str, int] = {}
        self.last_marker: dict = {}

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def target_object(self, plan: dict | None):
        """The pick object of the plan's task, else of the first task; None without tasks."""
        tasks = self.scenario.tasks
        index = plan.get("task") if plan else None
        if index is None or not 0 <= int(index) < len(tasks):
            index = 0
        if not tasks:
            return None
        return self.scenario.object(tasks[int(index)].pick)

    def step(self, ctx: StepContext) -> dict[str, dict]:
        camera = ctx.inputs[keys.CAMERA]
        obj = self.target_object(ctx.inputs[keys.PLAN])
        radius = obj.radius if obj is not None else DEFAULT_RADIUS
        shape = obj.shape if obj is not None else "cylinder"
        name = obj.name if obj is not None else None
        if camera is None or not ctx.fresh(keys.CAMERA):
            self._count("camera_stale")
            report = not_visible_report(self.desired.get(radius, camera_matrix(), shape))
        else:
            try:
                K = validate_intrinsics(camera["K"])
                report = perceive(camera["image"], K, self.desired.get(radius, K, shape), self.config)
                self._count("visible" if report.detection.visible else "not_visible")
            except PerceptionError as exc:
                self._count("bad_image")
                if self.counts["bad_image"] <= 5 or self.counts["bad_image"] % 100 == 0:
                    log.warning("frame dropped (%d so far): %s", self.counts["bad_image"], exc)
                report = not_visible_report(self.desired.get(radius, camera_matrix(), shape))
        frame_stamp = camera.get("stamp") if camera is not None and ctx.fresh(keys.CAMERA) else None
        self.last_marker = marker_message(report, name, frame_stamp, self.config.servo.max_speed)
        return {
            keys.MARKER: self.last_marker,
            keys.telemetry("perception", "servo"): telemetry_message(report),
        }

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        """After an unexpected error: nothing seen, zero twist (never a stale command)."""
        obj = self.target_object(None)
        report = not_visible_report(self.desired.get(obj.radius if obj else DEFAULT_RADIUS, camera_matrix()))
        return {keys.MARKER: marker_message(report, obj.name if obj else None)}

    def param_declarations(self):
        return run_params.PARAMS

    def state_message(self) -> dict:
        """The last marker report (visible, aligned, the servo twist) and the frame counts."""
        return {"marker": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in self.last_marker.items()},
                "frames": dict(self.counts)}

    def health_extra(self) -> dict:
        return {"frames": dict(self.counts)}
