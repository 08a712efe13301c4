"""The process runtime: one lifecycle for every mobman process.

* ``Node``: a bus session plus what every process on the robot owes the others:
  the liveliness token ``alive/<name>``, ``health/<name>`` at 1 Hz, structured
  logging, and a clean stop on SIGINT/SIGTERM.
* ``Process``: the lifecycle that ``main_for`` drives for the controllers, the
  simulator and the hardware bridges alike (nav2's configure / activate /
  run): ``__init__(settings)`` configures (a ``MobmanError`` refuses the start
  with exit 2), ``activate(node)`` declares subscriptions, the runtime then
  announces ``alive/<name>``, ``run(node)`` works until the node stops and
  ``deactivate()`` cleans up.
* ``Service``: a ``Process`` whose work is one ``step(ctx)`` per control tick,
  triggered in lockstep by the simulator's ``clock`` (every declared input
  stamped with the tick) or periodically in real time (latest inputs, with age
  limits). See docs/internals.md.
* ``TickInbox``: messages by key and tick as the subscriber callbacks store
  them; the services' inputs and the simulator's commands both wait on one.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared import keys
from shared.bus import Bus, BusSettings, add_bus_arguments, bus_settings_from_args
from shared.exceptions import MessageError, MobmanError, SettingsError
from shared.params import Param, ParamSet, Rule
from shared.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError, load_scenario, robot_map
from shared.service_interface import ServiceInterface

TIME_MODES = ("lockstep", "realtime")
# Real time: "clock" steps on each tick's clock once its inputs are in (the timer without a clock),
# "timer" always on the free-running timer (the behaviour before issue 21; for comparison).
REALTIME_TRIGGERS = ("clock", "timer")
# Lockstep: an input (or command) that missed a whole timeout is waited for only this
# long from then on, until it shows up again, so a dead producer costs one timeout and
# not one per tick (the controllers then ramp down quickly).
ABSENT_WAIT_S = 0.05  # s
HEALTH_PERIOD_S = 1.0
# after SIGTERM/SIGINT a process that has not stopped cleanly in this time exits anyway
# (`mobman run` escalates to SIGKILL after 5 s; this covers a run that is itself gone)
STOP_GRACE_S = 15.0
# Ticks buffered per key: enough for any lag and for producers a few ticks ahead, bounded so that
# a real-time run (nothing consumes by tick there but the trigger) or a flood of future ticks
# cannot grow a process without limit (a 230 kB camera frame a tick is 4.6 MB/s).
MAX_BUFFERED_TICKS = 64
# Real time with a clock (the simulator): a service steps as soon as the inputs of the newest tick
# are in, or this share of a control period after that tick's clock, whichever comes first.
REALTIME_INPUT_WAIT = 0.6
# Real time without a clock for this many periods (hardware: no simulator, or the clock stopped):
# the service steps on its own free-running timer, so stale inputs still bring ramped stops.
CLOCKLESS_PERIODS = 2.0


# --- logging -------------------------------------------------------------------
class _KeyValueFormatter(logging.Formatter):
    def __init__(self, service: str, as_json: bool):
        super().__init__()
        self.service = service
        self.as_json = as_json

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z"
        if self.as_json:
            return json.dumps({"ts": ts, "level": record.levelname.lower(), "service": self.service, "logger": record.name, "msg": text})
        return f"{ts} {record.levelname.lower():7s} {self.service}: {text}"


def setup_logging(service: str, level: str = "info", as_json: bool | None = None) -> None:
    """Structured log lines on stderr: text by default, JSON with MOBMAN_LOG_FORMAT=json."""
    if as_json is None:
        as_json = os.environ.get("MOBMAN_LOG_FORMAT", "text") == "json"
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_KeyValueFormatter(service, as_json))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


# --- health ---------------------------------------------------------------------
class Health:
    """Loop statistics for ``health/<service>``: rate, compute p50/p99, misses, counters."""

    def __init__(self, window: int = 1000):
        self._compute: deque[float] = deque(maxlen=window)
        self._steps: deque[float] = deque(maxlen=window)
        self.deadline_misses = 0
        self.counters: dict[str, int] = {}
        self._lock = threading.Lock()

    def record_step(self, compute_s: float, now: float | None = None) -> None:
        with self._lock:
            self._compute.append(compute_s)
            self._steps.append(time.monotonic() if now is None else now)

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.counters[name] = self.counters.get(name, 0) + n

    def miss(self) -> None:
        with self._lock:
            self.deadline_misses += 1

    def snapshot(self) -> dict:
        with self._lock:
            compute = np.array(self._compute) if self._compute else np.zeros(1)
            steps = list(self._steps)
            counters = dict(self.counters)
            misses = self.deadline_misses
        now = time.monotonic()
        recent = [t for t in steps if now - t <= 2.0]
        rate = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) >= 2 and recent[-1] > recent[0] else 0.0
        return {
            "loop_rate_hz": float(rate),
            "compute_p50_ms": float(np.percentile(compute, 50) * 1e3),
            "compute_p99_ms": float(np.percentile(compute, 99) * 1e3),
            "deadline_misses": int(misses),
            "steps": len(steps),
            "counters": counters,
        }


# --- settings -------------------------------------------------------------------
@dataclass
class Settings:
    """One typed settings object per process, validated at start-up."""

    name: str
    bus: BusSettings
    time_mode: str = "lockstep"
    rate: float = 20.0
    lockstep_timeout: float = 1.0
    realtime_trigger: str = "clock"
    log_level: str = "info"
    seed: int = 0
    args: argparse.Namespace = field(default_factory=argparse.Namespace)
    # The run's scenario, loaded and validated once by main_for for processes that need it.
    scenario: Scenario | None = None
    scenario_path: str | None = None

    def __post_init__(self):
        if self.time_mode not in TIME_MODES:
            raise SettingsError(f"time mode {self.time_mode!r}: expected lockstep or realtime")
        if not 0.1 <= self.rate <= 2000.0:
            raise SettingsError(f"rate {self.rate} Hz outside [0.1, 2000]")
        if self.lockstep_timeout <= 0:
            raise SettingsError("lockstep timeout must be positive")
        if self.realtime_trigger not in REALTIME_TRIGGERS:
            raise SettingsError(f"realtime trigger {self.realtime_trigger!r}: expected clock or timer")
        if not 0 <= self.seed <= 2**32 - 1:  # numpy refuses a negative seed deep inside a step
            raise SettingsError(f"seed {self.seed}: expected an integer in [0, {2**32 - 1}]")


def build_parser(name: str, add_arguments=None, description: str | None = None,
                 needs_scenario: bool = False) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"mobman service {name}", description=description)
    add_bus_arguments(parser)
    g = parser.add_argument_group("runtime")
    if needs_scenario:
        g.add_argument("--scenario", help="scenario TOML file (env MOBMAN_SCENARIO; default: the bundled paper scenario)")
    g.add_argument("--time-mode", choices=TIME_MODES, help="lockstep (follow the sim clock) or realtime (env MOBMAN_TIME_MODE)")
    g.add_argument("--rate", type=float, help="control rate in Hz for realtime (env MOBMAN_RATE, default 20)")
    g.add_argument("--lockstep-timeout", type=float, help="s to wait for a tick's inputs before stepping with them stale (default 1.0)")
    g.add_argument("--realtime-trigger", choices=REALTIME_TRIGGERS,
                   help="realtime: step on each tick's clock once its inputs are in (clock, default) or on a "
                   "free-running timer (timer) (env MOBMAN_REALTIME_TRIGGER)")
    g.add_argument("--seed", type=int, help="seed of the service's random generator (env MOBMAN_SEED)")
    g.add_argument("--log-level", default=None, help="debug, info, warning (env MOBMAN_LOG_LEVEL)")
    if add_arguments is not None:
        own = argparse.ArgumentParser(add_help=False)
        add_arguments(own)
        add_arguments(parser.add_argument_group(name))
        _defaults_from_env(parser, own)
    return parser


def _defaults_from_env(parser: argparse.ArgumentParser, own: argparse.ArgumentParser, env: Mapping[str, str] | None = None) -> None:
    """A service option ``--foo-bar`` takes its default from ``MOBMAN_FOO_BAR``."""
    env = os.environ if env is None else env
    for action in own._actions:
        if not action.option_strings or action.dest == "help":
            continue
        value: Any = env.get("MOBMAN_" + action.dest.upper())
        if value is None:
            continue
        if callable(action.type):
            try:
                value = action.type(value)
            except (TypeError, ValueError) as exc:
                raise SettingsError(f"MOBMAN_{action.dest.upper()}={value!r}: {exc}") from exc
        elif isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            value = value.lower() in ("1", "true", "yes", "on")
        parser.set_defaults(**{action.dest: value})


def settings_from_args(name: str, args: argparse.Namespace, env: Mapping[str, str] | None = None) -> Settings:
    env = os.environ if env is None else env
    return Settings(
        name=name,
        bus=bus_settings_from_args(args, env),
        time_mode=args.time_mode or env.get("MOBMAN_TIME_MODE", "lockstep"),
        rate=args.rate if args.rate is not None else float(env.get("MOBMAN_RATE", 20.0)),
        lockstep_timeout=args.lockstep_timeout if args.lockstep_timeout is not None else float(env.get("MOBMAN_LOCKSTEP_TIMEOUT", 1.0)),
        realtime_trigger=getattr(args, "realtime_trigger", None) or env.get("MOBMAN_REALTIME_TRIGGER", "clock"),
        log_level=args.log_level or env.get("MOBMAN_LOG_LEVEL", "info"),
        seed=args.seed if args.seed is not None else int(env.get("MOBMAN_SEED", 0)),
        args=args,
        scenario_path=getattr(args, "scenario", None) or env.get("MOBMAN_SCENARIO") or None,
    )


def load_run_scenario(settings: Settings, world: bool = False) -> Settings:
    """Load and validate the scenario of the run (``--scenario``, else the bundled paper scenario).

    ``world``: the process is the simulator and gets the whole world; every other process gets the
    robot's map (``robot_map``: without the ``[sensors] unmapped_obstacles``).
    Raises ScenarioError (a MobmanError: the process refuses to start with exit 2).
    """
    path = settings.scenario_path or str(DEFAULT_SCENARIO)
    settings.scenario_path = path
    scenario = load_scenario(path)
    settings.scenario = scenario if world else robot_map(scenario)
    return settings


# --- node -----------------------------------------------------------------------
class Node:
    """A bus session with liveliness, health and signal handling. Use as a context manager.

    ``health_extra`` (a callable returning a dict) adds service figures to
    ``health/<name>``. ``stopping`` is set by SIGINT/SIGTERM.
    """

    def __init__(self, settings: Settings, health_extra=None, install_signals: bool = True, announce: bool = True,
                 bus_factory=None):
        self.settings = settings
        self.name = settings.name
        self.log = logging.getLogger(f"mobman.{self.name}")
        self.bus = bus_factory(settings.bus, self.name) if bus_factory is not None else Bus(settings.bus, name=self.name)
        self.health = Health()
        self.stopping = threading.Event()
        self._health_extra = health_extra
        self._install_signals = install_signals
        self._health_thread: threading.Thread | None = None
        self._announce_on_enter = announce
        self._token = None
        self._exit_timer: threading.Timer | None = None

    def announce(self) -> None:
        """Declare ``alive/<name>``. Do it once subscriptions are in place, so that
        whoever sees the token can rely on the node hearing it."""
        if self._token is None:
            self.bus.declare_authority(self.name)  # first: whoever sees alive/<name> can hear the session
            self._token = self.bus.declare_token(keys.alive(self.name))

    def __enter__(self) -> "Node":
        if self._install_signals and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, self._on_signal)
            signal.signal(signal.SIGINT, self._on_signal)
        self.bus.open()
        if self._announce_on_enter:
            self.announce()
        self._health_thread = threading.Thread(target=self._health_loop, name="health", daemon=True)
        self._health_thread.start()
        self.log.info("started robot=%s mode=%s time_mode=%s", self.settings.bus.robot, self.settings.bus.mode, self.settings.time_mode)
        return self

    def __exit__(self, *exc) -> None:
        self.stopping.set()
        if self._health_thread is not None:
            self._health_thread.join(timeout=2.0)
        self.bus.close()
        self.log.info("stopped")

    def _on_signal(self, signum, _frame) -> None:
        self.log.info("signal %s: stopping", signal.Signals(signum).name)
        self.stopping.set()
        if self._exit_timer is None:
            # A stop that hangs (a bus close with its router gone, a loop blocked in a device read)
            # must not leave the process behind: after the grace period it exits anyway. Its
            # silence is then what the others see, and stale inputs bring the robot to a ramped stop.
            self._exit_timer = threading.Timer(STOP_GRACE_S, self._exit_now, args=(signum,))
            self._exit_timer.daemon = True
            self._exit_timer.start()

    def _exit_now(self, signum: int) -> None:
        self.log.error("still running %.0f s after %s: exiting without a clean stop", STOP_GRACE_S, signal.Signals(signum).name)
        logging.shutdown()
        os._exit(128 + signum)

    def health_report(self) -> dict:
        report = {"service": self.name, "time_mode": self.settings.time_mode, **self.health.snapshot()}
        report["drops"] = self.bus.drops.snapshot()
        report["authority"] = self.bus.authority.snapshot()
        if self._health_extra is not None:
            try:
                report.update(self._health_extra())
            except Exception:
                self.log.exception("health_extra failed")
        return report

    def _health_loop(self) -> None:
        while not self.stopping.wait(HEALTH_PERIOD_S):
            try:
                self.bus.publish(keys.health(self.name), self.health_report())
            except Exception:  # the bus may be closing under us at shutdown
                if not self.stopping.is_set():
                    self.log.exception("health publish failed")


# --- process --------------------------------------------------------------------------
class Process:
    """The lifecycle of every mobman process, driven by ``main_for``.

    ``__init__(settings)`` configures: it builds typed settings and objects and
    raises a ``MobmanError`` to refuse the start (exit 2). ``activate(node)``
    declares subscriptions on the open node; the runtime then announces
    ``alive/<name>``, so whoever sees the token can rely on being heard.
    ``run(node)`` does the work until ``node.stopping`` is set; ``deactivate()``
    runs after it, before the session closes.
    """

    name: str = "process"
    needs_scenario: bool = False  # main_for loads --scenario into settings.scenario
    sees_world: bool = False  # the simulator: settings.scenario is the world, not the robot's map
    exit_code: int = 0  # what main_for returns after run ends

    @classmethod
    def add_arguments(cls, parser) -> None:
        """Add the process's own options (each defaults from MOBMAN_<OPTION>)."""

    def __init__(self, settings: Settings):
        self.settings = settings

    def activate(self, node: Node) -> None:
        """Subscribe and declare what the process needs, before it is announced."""

    def run(self, node: Node) -> None:
        node.stopping.wait()

    def deactivate(self) -> None:
        """Clean up after run (the node is still open)."""

    def health_extra(self) -> dict:
        return {}

    # the run-time interface (shared/service_interface.py): srv/<name>/state and srv/<name>/params
    def param_declarations(self) -> tuple[Param, ...]:
        """The process's run-time parameters (paths from ``self``); none by default."""
        return ()

    def param_rules(self) -> tuple[Rule, ...]:
        """Cross-parameter checks beyond those of the configuration objects' own ``__post_init__``."""
        return ()

    def state_message(self) -> dict:
        """What ``srv/<name>/state`` answers: read only immutable snapshots (it runs on a Zenoh thread)."""
        return {}

    def service_interface(self) -> ServiceInterface:
        """The queryables, built once from the declarations (their values now are the defaults)."""
        if getattr(self, "_interface", None) is None:
            decls = self.param_declarations()
            params = ParamSet(self, decls, self.param_rules()) if decls else None
            self._interface = ServiceInterface(self.name, params, self.state_message)
        return self._interface


# --- inbox ------------------------------------------------------------------------------
class TickInbox:
    """Messages of declared keys by tick, the latest of each, and who is alive.

    The subscriber callbacks (``on_message``, ``on_alive``) only store and
    notify; the process loop waits on ``cv``. A key that missed a whole lockstep
    timeout is ``absent``: it is waited for only ABSENT_WAIT_S until it comes
    again.
    """

    def __init__(self, tick_keys):
        self.cv = threading.Condition()
        self.by_tick: dict[str, dict[int, dict]] = {k: {} for k in tick_keys}
        self.latest: dict[str, dict] = {}
        self.received_at: dict[str, float] = {}
        self.alive: set[str] = set()
        self.absent: set[str] = set()

    def on_message(self, key: str, msg: dict) -> None:
        now = time.monotonic()
        with self.cv:
            self.latest[key] = msg
            self.received_at[key] = now
            tick = msg.get("tick")
            if tick is not None and key in self.by_tick:
                buf = self.by_tick[key]
                buf[tick] = msg
                if len(buf) > MAX_BUFFERED_TICKS:
                    del buf[next(iter(buf))]  # the oldest inserted: ticks come in order
            self.absent.discard(key)
            self.cv.notify_all()

    def on_alive(self, suffix: str, alive: bool) -> None:
        name = suffix.split("/", 1)[1] if "/" in suffix else suffix
        with self.cv:
            (self.alive.add if alive else self.alive.discard)(name)
            self.cv.notify_all()

    def missing(self, wanted: dict[str, int], waited: float) -> list[str]:
        """Keys whose message of the wanted tick is not here (absent ones only for ABSENT_WAIT_S). Hold cv."""
        return [k for k, tick in wanted.items()
                if tick not in self.by_tick[k] and not (k in self.absent and waited >= ABSENT_WAIT_S)]

    def forget_before(self, key: str, tick: int) -> None:
        """Drop the buffered messages of key older than tick. Hold cv."""
        buf = self.by_tick[key]
        for t in [t for t in buf if t < tick]:
            del buf[t]

    def clear_ticks(self) -> None:
        """Forget every buffered tick (the clock restarted). Hold cv."""
        for buf in self.by_tick.values():
            buf.clear()


# --- service ------------------------------------------------------------------------
@dataclass(frozen=True)
class Input:
    """A declared input of a Service.

    lag: in lockstep, use the message stamped tick k - lag (so a loop can be
    closed without waiting on itself). required: in lockstep, the step waits for
    it. max_age: in realtime, seconds after which it is stale (default: three
    control periods). producer: see below.
    """

    lag: int = 0
    required: bool = True
    max_age: float | None = None
    # An optional input's producer (a process name): in lockstep it is waited for like a required
    # one while that process is alive, so a run does not depend on whether it came in time.
    producer: str | None = None


@dataclass
class StepContext:
    tick: int | None
    stamp: float
    dt: float
    mode: str
    inputs: dict[str, dict | None]
    fresh_keys: frozenset[str]
    alive: frozenset[str]
    rng: np.random.Generator
    # services held by more than one session (shared/authority.py): a second commander
    conflicts: frozenset[str] = frozenset()

    def fresh(self, key: str) -> bool:
        return key in self.fresh_keys

    def all_fresh(self) -> bool:
        return all(k in self.fresh_keys for k in self.inputs)

    def stale(self) -> list[str]:
        return [k for k in self.inputs if k not in self.fresh_keys]


class Service(Process):
    """A controller: subclasses set ``name``, ``inputs`` and write ``step``; the runtime triggers it."""

    inputs: dict[str, Input] = {}

    def step(self, ctx: StepContext) -> dict[str, dict]:
        raise NotImplementedError(f"{type(self).__name__} must implement step")

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        """Outputs to send when ``step`` raised: override to command a ramped stop."""
        return {}

    def activate(self, node: Node) -> None:
        self._runner = ServiceRunner(self, node)
        self._runner.subscribe()

    def run(self, node: Node) -> None:
        self._runner.loop()


class ServiceRunner:
    """Runs a Service on a Node with the lockstep or periodic trigger."""

    def __init__(self, service: Service, node: Node):
        self.service = service
        self.node = node
        self.settings = node.settings
        self.mode = self.settings.time_mode
        self.period = 1.0 / self.settings.rate
        self.rng = np.random.default_rng(self.settings.seed)
        self.inbox = TickInbox(service.inputs)
        self._pending: deque[tuple[int, float, float, float]] = deque()  # (tick, stamp, dt, arrival)
        self._last_clock: dict | None = None
        self._last_clock_at = 0.0
        self._last_tick_done: int | None = None
        self._step_errors = 0
        self.interface = service.service_interface()
        # Lockstep and the real-time "clock" trigger step on each clock; "timer" uses it for tick and stamp only.
        self._clock_triggers = self.mode == "lockstep" or self.settings.realtime_trigger == "clock"

    # callbacks: store and notify, nothing else
    def _on_clock(self, _key: str, msg: dict) -> None:
        now = time.monotonic()
        with self.inbox.cv:
            if self._last_clock is not None and msg["tick"] <= self._last_clock["tick"]:
                if msg.get("src") == self._last_clock.get("src"):
                    # the same clock going back (or repeating) is not a restart: one message never resets a service
                    self.node.health.count("clock_not_forward")
                    return
                self._reset_ticks()  # another session's clock: the simulator really restarted
            self._last_clock = msg
            self._last_clock_at = now
            if self._clock_triggers:
                self._pending.append((msg["tick"], msg["stamp"], msg["dt"], now))
            self.inbox.cv.notify_all()

    def _reset_ticks(self) -> None:
        self.inbox.clear_ticks()
        self._pending.clear()
        self._last_tick_done = None

    def subscribe(self) -> None:
        bus = self.node.bus
        for key in self.service.inputs:
            bus.subscribe(key, self.inbox.on_message)
        bus.subscribe(keys.CLOCK, self._on_clock)
        bus.watch_liveliness(keys.ALIVE_ALL, self.inbox.on_alive)
        self.interface.declare(bus)

    def _forget_before(self, tick: int) -> None:
        """Drop buffered inputs a few ticks older than what the step of ``tick`` uses. Hold cv."""
        for key, spec in self.service.inputs.items():
            self.inbox.forget_before(key, tick - spec.lag - 4)

    # lockstep ------------------------------------------------------------------
    def _wanted(self, tick: int) -> dict[str, int]:
        """The required inputs of ``tick`` and the tick each must be stamped with."""
        alive = self.inbox.alive
        return {key: tick - spec.lag for key, spec in self.service.inputs.items()
                if (spec.required or (spec.producer is not None and spec.producer in alive)) and tick - spec.lag >= 0}

    def _lockstep_context(self, tick: int, stamp: float, dt: float) -> StepContext:
        inbox = self.inbox
        inputs, fresh = {}, set()
        for key, spec in self.service.inputs.items():
            want = tick - spec.lag
            msg = inbox.by_tick[key].get(want)
            if msg is not None:
                fresh.add(key)
            elif not spec.required or want < 0:
                msg = inbox.latest.get(key)
                if msg is not None and msg.get("tick") is not None and msg["tick"] >= want - 3:
                    fresh.add(key)
            else:
                msg = inbox.latest.get(key)  # stale: the service sees what it had
            inputs[key] = msg
        self._forget_before(tick)
        return StepContext(tick, stamp, dt, "lockstep", inputs, frozenset(fresh), frozenset(inbox.alive), self.rng,
                           self.node.bus.authority.conflicts())

    def _next_lockstep(self, timeout: float) -> StepContext | None:
        cv = self.inbox.cv
        with cv:
            deadline = time.monotonic() + timeout
            while not self.node.stopping.is_set():
                while self._pending and self._last_tick_done is not None and self._pending[0][0] <= self._last_tick_done:
                    self._pending.popleft()
                if self._pending:
                    tick, stamp, dt, arrival = self._pending[0]
                    waited = time.monotonic() - arrival
                    missing = self.inbox.missing(self._wanted(tick), waited)
                    if not missing or waited >= self.settings.lockstep_timeout:
                        if missing:
                            self.node.health.count("lockstep_timeouts")
                            self.inbox.absent.update(missing)
                        self._pending.popleft()
                        self._last_tick_done = tick
                        return self._lockstep_context(tick, stamp, dt)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                cv.wait(min(remaining, 0.02))
        return None

    # realtime ------------------------------------------------------------------
    def _realtime_context(self, clock: tuple[int, float] | None = None) -> StepContext:
        """Real time: the latest inputs, fresh when younger than their max_age.

        ``clock`` (tick, stamp): a step triggered by that tick's clock; an input stamped with the
        tick (or tick - lag) is taken over a newer or older latest one."""
        now = time.monotonic()
        inbox = self.inbox
        with inbox.cv:
            inputs, fresh = {}, set()
            for key, spec in self.service.inputs.items():
                msg = inbox.by_tick[key].get(clock[0] - spec.lag) if clock is not None else None
                if msg is None:
                    msg = inbox.latest.get(key)
                inputs[key] = msg
                max_age = spec.max_age if spec.max_age is not None else 3.0 * self.period
                if msg is not None and now - inbox.received_at[key] <= max_age:
                    fresh.add(key)
            if clock is not None:
                tick, stamp = clock
            elif self._last_clock is not None:
                tick, stamp = self._last_clock["tick"], self._last_clock["stamp"] + (now - self._last_clock_at)
            else:
                tick, stamp = None, time.time()
            alive = frozenset(inbox.alive)
        return StepContext(tick, stamp, self.period, "realtime", inputs, frozenset(fresh), alive, self.rng,
                           self.node.bus.authority.conflicts())

    def _next_realtime(self, timer_due: float) -> tuple[StepContext | None, bool]:
        """The next real-time step: (context, clock-triggered), or (None, False) when stopping.

        With a clock, tick-triggered: the step of tick k runs once the inputs stamped k (k - lag)
        are in, so the path from a sensor reading to the command answering it is the sum of its
        hops, not a free-running timer's phase; REALTIME_INPUT_WAIT periods after the clock it
        runs with what it has (age limits judge freshness, as without a clock). Only the newest
        tick is stepped: one whose successor's clock is already here is late, and skipped (counted).
        Without a clock for CLOCKLESS_PERIODS periods: on the timer (``timer_due``)."""
        cv = self.inbox.cv
        wait_limit = REALTIME_INPUT_WAIT * self.period
        with cv:
            while not self.node.stopping.is_set():
                now = time.monotonic()
                while self._pending and self._last_tick_done is not None and self._pending[0][0] <= self._last_tick_done:
                    self._pending.popleft()
                if len(self._pending) > 1:
                    self.node.health.count("realtime_ticks_skipped", len(self._pending) - 1)
                    while len(self._pending) > 1:
                        self._pending.popleft()
                if self._pending:
                    tick, stamp, _dt, arrival = self._pending[0]
                    waited = now - arrival
                    missing = self.inbox.missing(self._wanted(tick), waited)
                    if not missing or waited >= wait_limit:
                        if missing:
                            self.node.health.count("realtime_input_waits_expired")
                        self._pending.popleft()
                        self._last_tick_done = tick
                        self._forget_before(tick)
                        break
                    cv.wait(wait_limit - waited)
                    continue
                clockless = (not self._clock_triggers or self._last_clock is None
                             or now - self._last_clock_at > CLOCKLESS_PERIODS * self.period)
                if clockless and now >= timer_due:
                    return self._realtime_context(), False
                cv.wait(max(timer_due - now, 0.001) if clockless else self.period)
            else:
                return None, False
        return self._realtime_context((tick, stamp)), True

    # the loop ------------------------------------------------------------------
    def _run_step(self, ctx: StepContext) -> None:
        # the tick boundary: parameter changes due now apply before the step, never during it
        applied = self.interface.apply_due(ctx.tick, ctx.stamp)
        if applied:
            self.node.health.count("param_changes", len(applied))  # health/<name> counters
        t0 = time.perf_counter()
        try:
            outputs = self.service.step(ctx)
        except Exception:
            self._step_errors += 1
            self.node.health.count("step_errors")
            if self._step_errors <= 5 or self._step_errors % 100 == 0:
                self.node.log.exception("step failed (tick %s); sending safe outputs", ctx.tick)
            outputs = self.service.safe_outputs(ctx)
        compute = time.perf_counter() - t0
        self.node.health.record_step(compute)
        if self.mode == "realtime" and compute > self.period:
            self.node.health.miss()
        for key, msg in (outputs or {}).items():
            try:
                self.node.bus.publish(key, msg, stamp=ctx.stamp, tick=ctx.tick)
            except MessageError as exc:
                self.node.bus.drops.drop("invalid_output", str(exc), key)
            except (TypeError, ValueError) as exc:
                self.node.bus.drops.drop("unencodable_output", str(exc), key)

    def loop(self) -> None:
        stopping = self.node.stopping
        if self.mode == "lockstep":
            while not stopping.is_set():
                ctx = self._next_lockstep(timeout=0.2)
                if ctx is not None:
                    self._run_step(ctx)
        else:
            next_t = time.monotonic()
            while not stopping.is_set():
                ctx, by_clock = self._next_realtime(next_t)
                if ctx is None:
                    break
                self._run_step(ctx)
                now = time.monotonic()
                if by_clock:
                    next_t = now + self.period  # the timer takes over a period after the clock's last step
                    continue
                next_t += self.period
                if next_t - now < -self.period:
                    next_t = now  # fell far behind: do not burst to catch up
                    self.node.health.miss()


def parse_settings(process_cls: type[Process], argv: list[str] | None = None,
                   env: Mapping[str, str] | None = None) -> Settings:
    """The process's settings from its command line and the environment. Raises SettingsError."""
    parser = build_parser(process_cls.name, process_cls.add_arguments, process_cls.__doc__, process_cls.needs_scenario)
    return settings_from_args(process_cls.name, parser.parse_args(argv), env)


def configure_from_settings(process_cls: type[Process], settings: Settings) -> Process:
    """The configured process: its scenario loaded (if it needs one), then constructed. Raises MobmanError."""
    if process_cls.needs_scenario:
        load_run_scenario(settings, world=process_cls.sees_world)
    return process_cls(settings)


def configure(process_cls: type[Process], argv: list[str] | None = None, env: Mapping[str, str] | None = None):
    """What main_for does before it opens a node: for tests of a process's step without a network."""
    return configure_from_settings(process_cls, parse_settings(process_cls, argv, env))


def main_for(process_cls: type[Process], argv: list[str] | None = None, bus_factory=None) -> int:
    """Entry point of every process (``python -m services.<name>``, ``python -m sim``).

    Settings → configure → activate → announce → run → deactivate. Use as
    ``raise SystemExit(main_for(MyProcess))``. Exit code: the process's
    ``exit_code`` after a clean stop (0 unless it says otherwise), 2 for bad
    settings, a bad scenario or any other ``MobmanError`` at configuration.
    ``bus_factory`` (settings, name) -> Bus lets a test run a process on another transport.
    """
    name = process_cls.name
    try:
        settings = parse_settings(process_cls, argv)
    except SettingsError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    setup_logging(name, settings.log_level)
    try:
        process = configure_from_settings(process_cls, settings)
    except ScenarioError as exc:  # one line on stderr, the same from every process
        print(f"{name}: invalid scenario: {exc}", file=sys.stderr)
        return 2
    except MobmanError as exc:  # bad settings: refuse to start
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    with Node(settings, health_extra=process.health_extra, announce=False, bus_factory=bus_factory) as node:
        try:
            process.activate(node)
            node.announce()
            process.run(node)
        finally:
            process.deactivate()
    return process.exit_code


# --- hardware bridges -----------------------------------------------------------------
class DeviceBridge(Process):
    """A hardware bridge: the device loop runs in its own thread, the node carries Zenoh.

    Subclasses build ``self.device`` (an object with ``run(stopping)`` and
    ``health()``) in ``__init__`` from their typed settings, subscribe to their
    command key in ``activate``, and publish readings with ``publish_reading``.
    """

    thread_name = "device"

    def __init__(self, settings: Settings):
        super().__init__(settings)
        self.node: Node | None = None
        self.device: Any = None  # built by the subclass: run(stopping), health()

    def describe(self) -> str:
        """One line for the log once the device loop runs."""
        return self.name

    def activate(self, node: Node) -> None:
        self.node = node
        # srv/<bridge>/state answers the device's own figures; a bridge has no run-time parameters
        # (its device settings, a port or a baud rate, are fixed for the life of the connection)
        self.service_interface().declare(node.bus)

    def state_message(self) -> dict:
        """The device line and its health figures (on a Zenoh thread: a copy, never a crash)."""
        try:
            figures = dict(self.device.health()) if self.device is not None else {}
        except RuntimeError as exc:  # the device thread changed its counters mid-copy
            figures = {"error": str(exc)}
        return {"device": self.describe(), **figures}

    def publish_reading(self, key: str, msg: dict, rejected: str) -> None:
        """Publish a device reading; one beyond its schema is counted as ``<rejected>_<reason>``, never a crash.
        The node's loop rate is the reading rate."""
        node = self.node
        t0 = time.monotonic()
        try:
            node.bus.publish(key, msg)
        except MessageError as exc:
            node.health.count(f"{rejected}_{exc.reason}")
        node.health.record_step(time.monotonic() - t0)

    def run(self, node: Node) -> None:
        thread = threading.Thread(target=self.device.run, args=(node.stopping,), name=self.thread_name, daemon=True)
        thread.start()
        node.log.info("%s", self.describe())
        node.stopping.wait()
        thread.join(timeout=3.0)

    def health_extra(self) -> dict:
        return self.device.health() if self.device is not None else {}
