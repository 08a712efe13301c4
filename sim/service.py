"""The simulator service: the thin shell around ``sim.world.World``.

It is the clock. In lockstep it publishes ``clock`` tick k and the sensors stamped k, waits (at
most ``--command-timeout`` s of wall time) for ``cmd/wheels``, ``cmd/arm`` and ``cmd/gripper``
stamped k, then steps to k+1; a command that does not come counts as zero for that tick (the
gripper holds its state). In realtime it steps on the wall clock at the scenario rate with the
latest commands (the world's COMMAND_TIMEOUT then zeroes a commander that went quiet).
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass

import numpy as np

from shared import keys, processes
from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, Process, Settings, TickInbox, main_for
from shared.scenario import Scenario
from sim import errors, sensors
from sim.platform import WheelErrors
from sim.world import Commands, World

log = logging.getLogger("mobman.sim")


def add_arguments(parser) -> None:
    parser.add_argument("--max-ticks", type=int, default=None, help="stop after this many steps (default: run until stopped)")
    parser.add_argument("--command-timeout", type=float, default=2.0,
                        help="lockstep: wall s to wait for a tick's commands before applying zero (default 2.0)")
    parser.add_argument("--laser-beams", type=int, default=181, choices=(181, 361),
                        help="beams over 180 degrees: 181 (1 degree) or 361 (0.5 degree)")
    parser.add_argument("--camera-every", type=int, default=1,
                        help="render the wrist camera every N ticks; 0 turns the camera off (default 1)")
    parser.add_argument("--publish-truth", action=argparse.BooleanOptionalAction, default=True,
                        help="publish truth/state and truth/events (default on)")
    parser.add_argument("--wait-for", default="",
                        help="comma-separated service names whose alive token must be present before tick 0")
    parser.add_argument("--start-timeout", type=float, default=30.0,
                        help="s to wait for --wait-for services before starting anyway (default 30)")


@dataclass
class SimSettings:
    """Typed, validated settings of the simulator."""

    scenario: Scenario
    max_ticks: int | None = None
    command_timeout: float = 2.0
    laser_beams: int = 181
    camera_every: int = 1
    publish_truth: bool = True
    wait_for: tuple[str, ...] = ()
    start_timeout: float = 30.0
    seed: int = 0

    def __post_init__(self):
        if self.max_ticks is not None and self.max_ticks < 0:
            raise SettingsError(f"--max-ticks {self.max_ticks}: must be >= 0")
        if not 0.0 < self.command_timeout <= 60.0:
            raise SettingsError(f"--command-timeout {self.command_timeout}: expected (0, 60] s")
        if self.camera_every < 0:
            raise SettingsError(f"--camera-every {self.camera_every}: must be >= 0")

    @classmethod
    def from_settings(cls, settings: Settings) -> "SimSettings":
        args = settings.args
        assert settings.scenario is not None  # needs_scenario: main_for loaded it
        return cls(
            scenario=settings.scenario, max_ticks=args.max_ticks, command_timeout=args.command_timeout,
            laser_beams=args.laser_beams, camera_every=args.camera_every, publish_truth=args.publish_truth,
            wait_for=tuple(n.strip() for n in args.wait_for.split(",") if n.strip()),
            start_timeout=args.start_timeout,
            # --seed on the command line replaces the scenario's seed (campaigns); nothing else does.
            seed=args.seed if args.seed is not None else settings.scenario.seed,
        )


def commands_from_messages(msgs: dict[str, dict | None], lockstep: bool) -> Commands:
    """Commands for one step. Lockstep: a missing wheel or arm command is zero, a missing gripper
    command keeps the gripper as it is. Realtime: missing means "nothing new"."""
    wheels, arm, grip = msgs[keys.CMD_WHEELS], msgs[keys.CMD_ARM], msgs[keys.CMD_GRIPPER]
    return Commands(
        wheels=(wheels["u_left"], wheels["u_right"]) if wheels is not None else ((0.0, 0.0) if lockstep else None),
        qd=np.asarray(arm["qd"], dtype=float) if arm is not None else (np.zeros(7) if lockstep else None),
        close=bool(grip["close"]) if grip is not None else None,
        wheels_lost=wheels is None and lockstep,
    )


class Simulator(Process):
    """mobman simulator: world, sensors and the lockstep clock.

    Publishes the world on its node and steps it; ``run`` blocks until stopped or max ticks.
    """

    name = processes.SIM
    needs_scenario = True
    sees_world = True  # the whole world, including what the robot's map lacks
    add_arguments = staticmethod(add_arguments)

    def __init__(self, settings: Settings, sim: SimSettings | None = None):
        super().__init__(settings)
        self.sim = sim = sim if sim is not None else SimSettings.from_settings(settings)
        sc = sim.scenario
        self.dt = 1.0 / sc.rate
        cfg = self.model = sc.sensors
        # Per-run constants and the world's offsets from the map, each from its own stream so the
        # ideal profile's streams (0-2) are what they always were.
        self.errors = errors.draw_errors(cfg, sim.laser_beams, np.random.default_rng([sim.seed, 3]))
        world_sc = errors.world_from_map(sc, cfg, np.random.default_rng([sim.seed, 4]))
        self.world = World.from_scenario(world_sc, np.random.default_rng([sim.seed, 0]))
        if cfg.profile != "ideal" or any(self.errors.odometry.wheel_scale) or self.errors.odometry.track_scale:
            odo = self.errors.odometry
            self.world.wheel_errors = WheelErrors(odo.wheel_scale, odo.track_scale, odo.slip_accel, odo.gyro_bias)
            self.world.gyro_drift = odo.gyro_drift
            self.world.drift_rng = np.random.default_rng([sim.seed, 5])
        self.laser_rng = np.random.default_rng([sim.seed, 1])
        self.camera_rng = np.random.default_rng([sim.seed, 2])
        self.joint_rng = np.random.default_rng([sim.seed, 6])
        self.laser = sensors.LaserConfig(beams=sim.laser_beams, range_max=cfg.laser_range_max,
                                         resolution=cfg.laser_resolution, range_std=cfg.laser_noise)
        self.camera_model = None
        if cfg.camera_intrinsics > 0.0:
            from sim.camera import CameraModel
            self.camera_model = CameraModel(self.errors.camera_K)
        self.brightness_phase = float(np.random.default_rng([sim.seed, 7]).uniform(0, 2 * np.pi))
        self.frames: list[np.ndarray] = []  # rendered frames not yet published (camera latency)
        self.inbox = TickInbox(keys.COMMANDS)
        self.command_timeouts = {k: 0 for k in keys.COMMANDS}
        self.node: Node | None = None
        self._render = None
        self._camera_warned = False
        self._camera_failures = 0
        self.summary: dict = {}  # srv/sim/state: the world as of the last published tick
        log.info("scenario %s (%s), seed %d, rate %.1f Hz, sensors %s: laser bias %+.4f m, wheel scale %s, "
                 "track %+.4f", sc.name, settings.scenario_path, sim.seed, sc.rate, cfg.profile,
                 self.errors.laser.bias, np.round(self.errors.odometry.wheel_scale, 4).tolist(),
                 self.errors.odometry.track_scale)

    def health_extra(self) -> dict:
        return {"tick": self.world.tick, "sim_time_s": self.world.t,
                "command_timeouts": dict(self.command_timeouts),
                "world": self.world.counters.as_dict()}

    # --- commands -------------------------------------------------------------------------------
    def wait_tick(self, tick: int, timeout: float) -> dict[str, dict | None]:
        """The commands stamped tick, waiting up to timeout s; missing ones are None."""
        inbox, stopping = self.inbox, self.node.stopping
        start = time.monotonic()
        deadline = start + timeout
        wanted = {k: tick for k in keys.COMMANDS}
        with inbox.cv:
            while not stopping.is_set():
                if not inbox.missing(wanted, time.monotonic() - start):
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                inbox.cv.wait(min(remaining, 0.05))
            got = {k: inbox.by_tick[k].get(tick) for k in keys.COMMANDS}
            inbox.absent.update(k for k, m in got.items() if m is None)
            for k in keys.COMMANDS:
                inbox.forget_before(k, tick + 1)
            return got

    def on_command(self, key: str, msg: dict) -> None:
        """A command (already heard by the authority check): in lockstep only for the tick being
        stepped or before it; one stamped for a tick not yet published is dropped, counted."""
        tick = msg.get("tick")
        if self.settings.time_mode == "lockstep" and tick is not None and tick > self.world.tick:
            self.node.bus.drops.drop("future_tick", f"tick {tick} > {self.world.tick}", key)
            return
        self.inbox.on_message(key, msg)

    def take_latest(self) -> dict[str, dict | None]:
        """Commands that came since the last call (realtime)."""
        inbox = self.inbox
        with inbox.cv:
            got = {k: inbox.latest.pop(k, None) for k in keys.COMMANDS}
            inbox.clear_ticks()
            return got

    # --- publishing -----------------------------------------------------------------------------
    def _publish(self, key: str, msg: dict) -> None:
        bus = self.node.bus
        try:
            bus.publish(key, msg, stamp=self.world.t, tick=self.world.tick)
        except MessageError as exc:  # a model bug must not stop the sim; count and go on
            bus.drops.drop("invalid_output", str(exc), key)

    def _camera_renderer(self):
        if self._render is None:
            try:
                from sim.camera import render_camera
            except ImportError as exc:
                if not self._camera_warned:
                    log.warning("no camera renderer (%s): sensor/camera is not published", exc)
                    self._camera_warned = True
                return None
            self._render = render_camera
        return self._render

    def _camera_frame(self, render, w: World) -> np.ndarray:
        """The frame to publish now: rendered with the camera's true intrinsics, brightness and extra
        noise, and ``camera_latency`` frames old (at the start, before that many exist, the oldest one:
        a frame every camera tick, as without latency)."""
        cfg = self.model
        gain = errors.brightness_gain(cfg, w.t, self.brightness_phase) if cfg.camera_brightness > 0.0 else 1.0
        image = render(w.scenario, w.objects, sensors.camera_pose(w), self.camera_rng,
                       brightness=gain, model=self.camera_model, object_yaws=w.object_yaw)
        image = errors.add_pixel_noise(image, cfg.camera_noise, self.camera_rng)
        self.frames.append(image)
        if len(self.frames) <= cfg.camera_latency:
            return self.frames[0]
        return self.frames.pop(0)

    def state_message(self) -> dict:
        """The world in brief: time, the platform, what is held, objects, people, contacts, counters."""
        return dict(self.summary)

    def _summarize(self) -> None:
        w, p = self.world, self.world.platform
        self.summary = {"tick": w.tick, "t": w.t, "x": p.x, "y": p.y, "theta": p.theta, "v": p.v, "omega": p.omega,
                        "holding": w.gripper.holding, "collision": bool(w.collision),
                        "objects": {name: pos.tolist() for name, pos in sorted(w.objects.items())},
                        "movers": w.movers().tolist(), "command_timeouts": dict(self.command_timeouts),
                        "counters": w.counters.as_dict()}

    def publish_tick(self, mode: str) -> None:
        w = self.world
        self._summarize()
        self.service_interface().apply_due(w.tick, w.t)
        self._publish(keys.CLOCK, {"tick": w.tick, "dt": self.dt, "mode": mode})
        self._publish(keys.ODOM, sensors.odom_message(w))
        self._publish(keys.JOINTS, sensors.joints_message(w, self.model.joint_noise, self.joint_rng))
        self._publish(keys.GRIPPER, sensors.gripper_message(w))
        self._publish(keys.SCAN, sensors.scan_message(w, self.laser, self.laser_rng, self.model,
                                                      self.errors.laser, self.dt))
        if self.sim.camera_every and w.tick % self.sim.camera_every == 0:
            render = self._camera_renderer()
            if render is not None:
                try:
                    image = self._camera_frame(render, w)
                except Exception:  # another module's bug must not stop the clock: count, log rarely
                    self.node.health.count("camera_errors")
                    self._camera_failures += 1
                    if self._camera_failures <= 3 or self._camera_failures % 1000 == 0:
                        log.exception("camera render failed (tick %d)", w.tick)
                else:
                    self._publish(keys.CAMERA, sensors.camera_message(image))
        events = w.drain_events()
        if self.sim.publish_truth:
            self._publish(keys.TRUTH_STATE, sensors.truth_state(w))
            for event in events:
                self._publish(keys.TRUTH_EVENTS, event)

    # --- lifecycle ------------------------------------------------------------------------------
    def activate(self, node: Node) -> None:
        self.node = node
        for key in keys.COMMANDS:
            node.bus.subscribe(key, self.on_command)
        node.bus.watch_liveliness(keys.ALIVE_ALL, self.inbox.on_alive)
        self.service_interface().declare(node.bus)

    def wait_for_services(self) -> None:
        wanted = set(self.sim.wait_for)
        if not wanted:
            return
        inbox = self.inbox
        deadline = time.monotonic() + self.sim.start_timeout
        with inbox.cv:
            while not self.node.stopping.is_set() and not wanted <= inbox.alive:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    log.warning("starting without %s (not alive after %.0f s)",
                                ", ".join(sorted(wanted - inbox.alive)), self.sim.start_timeout)
                    return
                inbox.cv.wait(min(remaining, 0.1))
        log.info("services present: %s", ", ".join(sorted(wanted)))

    def _done(self) -> bool:
        return self.node.stopping.is_set() or (
            self.sim.max_ticks is not None and self.world.tick >= self.sim.max_ticks)

    def step_once(self, msgs: dict[str, dict | None], lockstep: bool) -> None:
        t0 = time.perf_counter()
        self.world.step(commands_from_messages(msgs, lockstep), self.dt)
        self.node.health.record_step(time.perf_counter() - t0)

    def run(self, node: Node) -> None:
        self.wait_for_services()
        mode = self.settings.time_mode
        next_t = time.monotonic()
        while True:
            self.publish_tick(mode)
            if self._done():
                break
            if mode == "lockstep":
                msgs = self.wait_tick(self.world.tick, self.sim.command_timeout)
                if node.stopping.is_set():
                    break
                for key, msg in msgs.items():
                    if msg is None:
                        self.command_timeouts[key] += 1
                        node.health.count(f"command_timeout:{key}")
                self.step_once(msgs, lockstep=True)
            else:
                next_t += self.dt
                delay = next_t - time.monotonic()
                if delay > 0:
                    if node.stopping.wait(delay):
                        break
                elif delay < -self.dt:
                    node.health.miss()
                    next_t = time.monotonic()  # far behind: do not burst to catch up
                self.step_once(self.take_latest(), lockstep=False)
        log.info("stopped at tick %d (t = %.2f s)", self.world.tick, self.world.t)


def main(argv: list[str] | None = None) -> int:
    """``python -m sim``: exit 0 after a clean stop, 2 for a bad scenario or settings."""
    return main_for(Simulator, argv)
