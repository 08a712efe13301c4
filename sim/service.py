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
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from shared import codec, messages
from shared.exceptions import MessageError, SettingsError
from shared.runtime import Node, Settings, build_parser, settings_from_args, setup_logging
from shared.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError, load_scenario
from sim import sensors
from sim.world import Commands, World

log = logging.getLogger("mobman.sim")

COMMAND_KEYS = ("cmd/wheels", "cmd/arm", "cmd/gripper")
# Ground truth feeds metrics.json: a lost message is a wrong metric. The bus publishes keys outside
# the control prefixes with congestion control DROP, so the sim declares these itself with BLOCK.
RELIABLE_KEYS = ("truth/state", "truth/events")


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario TOML file (default: the paper's)")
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


@dataclass
class _Inbox:
    """Commands received by the subscriber callbacks (which only store and notify)."""

    cv: threading.Condition = field(default_factory=threading.Condition)
    by_tick: dict[str, dict[int, dict]] = field(default_factory=lambda: {k: {} for k in COMMAND_KEYS})
    latest: dict[str, dict] = field(default_factory=dict)
    alive: set[str] = field(default_factory=set)
    # Commands that missed a whole timeout are waited for only ABSENT_WAIT_S until they
    # come again: a dead commander costs one timeout, not one per tick.
    absent: set[str] = field(default_factory=set)

    def on_command(self, key: str, msg: dict) -> None:
        with self.cv:
            tick = msg.get("tick")
            if tick is not None:
                self.by_tick[key][tick] = msg
            self.latest[key] = msg
            self.absent.discard(key)
            self.cv.notify_all()

    def on_alive(self, suffix: str, alive: bool) -> None:
        name = suffix.split("/", 1)[1] if "/" in suffix else suffix
        with self.cv:
            (self.alive.add if alive else self.alive.discard)(name)
            self.cv.notify_all()

    def wait_tick(self, tick: int, timeout: float, stopping: threading.Event) -> dict[str, dict | None]:
        """The commands stamped tick, waiting up to timeout s; missing ones are None."""
        start = time.monotonic()
        deadline = start + timeout
        with self.cv:
            while not stopping.is_set():
                waited = time.monotonic() - start
                if all(tick in self.by_tick[k] or (k in self.absent and waited >= ABSENT_WAIT_S) for k in COMMAND_KEYS):
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.cv.wait(min(remaining, 0.05))
            got = {k: self.by_tick[k].get(tick) for k in COMMAND_KEYS}
            self.absent.update(k for k, m in got.items() if m is None)
            for buf in self.by_tick.values():
                for t in [t for t in buf if t <= tick]:
                    del buf[t]
            return got

    def take_latest(self) -> dict[str, dict | None]:
        """Commands that came since the last call (realtime)."""
        with self.cv:
            got = {k: self.latest.pop(k, None) for k in COMMAND_KEYS}
            for buf in self.by_tick.values():
                buf.clear()
            return got


ABSENT_WAIT_S = 0.05  # s


def commands_from_messages(msgs: dict[str, dict | None], lockstep: bool) -> Commands:
    """Commands for one step. Lockstep: a missing wheel or arm command is zero, a missing gripper
    command keeps the gripper as it is. Realtime: missing means "nothing new"."""
    wheels, arm, grip = msgs["cmd/wheels"], msgs["cmd/arm"], msgs["cmd/gripper"]
    return Commands(
        wheels=(wheels["u_left"], wheels["u_right"]) if wheels is not None else ((0.0, 0.0) if lockstep else None),
        qd=np.asarray(arm["qd"], dtype=float) if arm is not None else (np.zeros(7) if lockstep else None),
        close=bool(grip["close"]) if grip is not None else None,
    )


class Simulator:
    """Publishes the world on a Node and steps it; ``run`` blocks until stopped or max ticks."""

    def __init__(self, settings: Settings, sim: SimSettings, node: Node):
        self.settings = settings
        self.sim = sim
        self.node = node
        sc = sim.scenario
        self.dt = 1.0 / sc.rate
        self.world = World.from_scenario(sc, np.random.default_rng([sim.seed, 0]))
        self.laser_rng = np.random.default_rng([sim.seed, 1])
        self.camera_rng = np.random.default_rng([sim.seed, 2])
        self.laser = sensors.LaserConfig(beams=sim.laser_beams)
        self.inbox = _Inbox()
        self.command_timeouts = {k: 0 for k in COMMAND_KEYS}
        self._render = None
        self._camera_warned = False
        self._camera_failures = 0
        self._reliable: dict[str, zenoh.Publisher] = {}

    def health_extra(self) -> dict:
        return {"tick": self.world.tick, "sim_time_s": self.world.t,
                "command_timeouts": dict(self.command_timeouts),
                "world": self.world.counters.as_dict()}

    # --- publishing -----------------------------------------------------------------------------
    def _publish(self, key: str, msg: dict) -> None:
        bus = self.node.bus
        try:
            if key in RELIABLE_KEYS:
                self._publish_reliable(key, msg)
            else:
                bus.publish(key, msg, stamp=self.world.t, tick=self.world.tick)
        except MessageError as exc:  # a model bug must not stop the sim; count and go on
            bus.drops.drop("invalid_output", str(exc), key)

    def _publish_reliable(self, key: str, msg: dict) -> None:
        """Like Bus.publish (header, validation) but on a publisher that blocks instead of dropping."""
        bus = self.node.bus
        pub = self._reliable.get(key)
        if pub is None:
            pub = bus.session.declare_publisher(bus.key(key), congestion_control=zenoh.CongestionControl.BLOCK,
                                                express=True)
            self._reliable[key] = pub
        out = {**msg, "stamp": self.world.t, "tick": self.world.tick, "seq": bus.next_seq(key)}
        payload = codec.encode(out)
        messages.validate(key, codec.decode(payload))
        pub.put(payload, attachment=bus.name.encode())

    def close(self) -> None:
        for pub in self._reliable.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass  # gone with the session
        self._reliable.clear()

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

    def publish_tick(self, mode: str) -> None:
        w = self.world
        self._publish("clock", {"tick": w.tick, "dt": self.dt, "mode": mode})
        self._publish("sensor/odom", sensors.odom_message(w))
        self._publish("sensor/joints", sensors.joints_message(w))
        self._publish("sensor/gripper", sensors.gripper_message(w))
        self._publish("sensor/scan", sensors.scan_message(w, self.laser, self.laser_rng))
        if self.sim.camera_every and w.tick % self.sim.camera_every == 0:
            render = self._camera_renderer()
            if render is not None:
                try:
                    image = render(w.scenario, w.objects, sensors.camera_pose(w), self.camera_rng)
                except Exception:  # another module's bug must not stop the clock: count, log rarely
                    self.node.health.count("camera_errors")
                    self._camera_failures += 1
                    if self._camera_failures <= 3 or self._camera_failures % 1000 == 0:
                        log.exception("camera render failed (tick %d)", w.tick)
                else:
                    self._publish("sensor/camera", sensors.camera_message(image))
        events = w.drain_events()
        if self.sim.publish_truth:
            self._publish("truth/state", sensors.truth_state(w))
            for event in events:
                self._publish("truth/events", event)

    # --- loop -----------------------------------------------------------------------------------
    def wait_for_services(self) -> None:
        wanted = set(self.sim.wait_for)
        if not wanted:
            return
        deadline = time.monotonic() + self.sim.start_timeout
        with self.inbox.cv:
            while not self.node.stopping.is_set() and not wanted <= self.inbox.alive:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    log.warning("starting without %s (not alive after %.0f s)",
                                ", ".join(sorted(wanted - self.inbox.alive)), self.sim.start_timeout)
                    return
                self.inbox.cv.wait(min(remaining, 0.1))
        log.info("services present: %s", ", ".join(sorted(wanted)))

    def _done(self) -> bool:
        return self.node.stopping.is_set() or (
            self.sim.max_ticks is not None and self.world.tick >= self.sim.max_ticks)

    def step_once(self, msgs: dict[str, dict | None], lockstep: bool) -> None:
        t0 = time.perf_counter()
        self.world.step(commands_from_messages(msgs, lockstep), self.dt)
        self.node.health.record_step(time.perf_counter() - t0)

    def run(self) -> None:
        bus = self.node.bus
        for key in COMMAND_KEYS:
            bus.subscribe(key, self.inbox.on_command)
        bus.watch_liveliness("alive/*", self.inbox.on_alive)
        self.wait_for_services()
        mode = self.settings.time_mode
        next_t = time.monotonic()
        while True:
            self.publish_tick(mode)
            if self._done():
                break
            if mode == "lockstep":
                msgs = self.inbox.wait_tick(self.world.tick, self.sim.command_timeout, self.node.stopping)
                if self.node.stopping.is_set():
                    break
                for key, msg in msgs.items():
                    if msg is None:
                        self.command_timeouts[key] += 1
                        self.node.health.count(f"command_timeout:{key}")
                self.step_once(msgs, lockstep=True)
            else:
                next_t += self.dt
                delay = next_t - time.monotonic()
                if delay > 0:
                    if self.node.stopping.wait(delay):
                        break
                elif delay < -self.dt:
                    self.node.health.miss()
                    next_t = time.monotonic()  # far behind: do not burst to catch up
                self.step_once(self.inbox.take_latest(), lockstep=False)
        log.info("stopped at tick %d (t = %.2f s)", self.world.tick, self.world.t)


def main(argv: list[str] | None = None) -> int:
    """``python -m sim``: exit 0 after a clean stop, 2 for a bad scenario or settings."""
    parser = build_parser("sim", add_arguments, "mobman simulator: world, sensors and the lockstep clock")
    try:
        args = parser.parse_args(argv)
        settings = settings_from_args("sim", args)
        scenario = load_scenario(args.scenario)
        sim = SimSettings(
            scenario=scenario, max_ticks=args.max_ticks, command_timeout=args.command_timeout,
            laser_beams=args.laser_beams, camera_every=args.camera_every, publish_truth=args.publish_truth,
            wait_for=tuple(n.strip() for n in args.wait_for.split(",") if n.strip()),
            start_timeout=args.start_timeout,
            # --seed on the command line replaces the scenario's seed (campaigns); nothing else does.
            seed=args.seed if args.seed is not None else scenario.seed,
        )
    except ScenarioError as exc:
        print(f"sim: invalid scenario: {exc}", file=sys.stderr)
        return 2
    except SettingsError as exc:
        print(f"sim: {exc}", file=sys.stderr)
        return 2
    setup_logging("sim", settings.log_level)
    log.info("scenario %s (%s), seed %d, rate %.1f Hz", scenario.name, args.scenario, sim.seed, scenario.rate)
    holder: dict = {}
    with Node(settings, health_extra=lambda: holder["sim"].health_extra() if "sim" in holder else {}) as node:
        simulator = Simulator(settings, sim, node)
        holder["sim"] = simulator
        try:
            simulator.run()
        finally:
            simulator.close()
    return 0
