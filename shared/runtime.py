"""The service runtime: the base every service runs on.

Two layers:

* ``Node``: a bus session plus what every process on the robot owes the others:
  the liveliness token ``alive/<name>``, ``health/<name>`` at 1 Hz, structured
  logging, and a clean stop on SIGINT/SIGTERM. The simulator and the hardware
  bridges drive their own loops on a Node.
* ``Service``: a controller whose work is one ``step(ctx)`` per control tick,
  triggered in lockstep by the simulator's ``clock`` (every declared input
  stamped with the tick) or periodically in real time (latest inputs, with age
  limits). See docs/internals.md.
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
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from shared.bus import Bus, BusSettings, add_bus_arguments, bus_settings_from_args
from shared.exceptions import MessageError, MobmanError, SettingsError

TIME_MODES = ("lockstep", "realtime")
ABSENT_WAIT_S = 0.05  # s, lockstep wait for an input that already missed a timeout
HEALTH_PERIOD_S = 1.0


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
        self._compute = deque(maxlen=window)
        self._steps = deque(maxlen=window)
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
    log_level: str = "info"
    seed: int = 0
    args: argparse.Namespace = field(default_factory=argparse.Namespace)

    def __post_init__(self):
        if self.time_mode not in TIME_MODES:
            raise SettingsError(f"time mode {self.time_mode!r}: expected lockstep or realtime")
        if not 0.1 <= self.rate <= 2000.0:
            raise SettingsError(f"rate {self.rate} Hz outside [0.1, 2000]")
        if self.lockstep_timeout <= 0:
            raise SettingsError("lockstep timeout must be positive")


def build_parser(name: str, add_arguments=None, description: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"mobman service {name}", description=description)
    add_bus_arguments(parser)
    g = parser.add_argument_group("runtime")
    g.add_argument("--time-mode", choices=TIME_MODES, help="lockstep (follow the sim clock) or realtime (env MOBMAN_TIME_MODE)")
    g.add_argument("--rate", type=float, help="control rate in Hz for realtime (env MOBMAN_RATE, default 20)")
    g.add_argument("--lockstep-timeout", type=float, help="s to wait for a tick's inputs before stepping with them stale (default 1.0)")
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
        value = env.get("MOBMAN_" + action.dest.upper())
        if value is None:
            continue
        if action.type is not None:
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
        log_level=args.log_level or env.get("MOBMAN_LOG_LEVEL", "info"),
        seed=args.seed if args.seed is not None else int(env.get("MOBMAN_SEED", 0)),
        args=args,
    )


# --- node -----------------------------------------------------------------------
class Node:
    """A bus session with liveliness, health and signal handling. Use as a context manager.

    ``health_extra`` (a callable returning a dict) adds service figures to
    ``health/<name>``. ``stopping`` is set by SIGINT/SIGTERM.
    """

    def __init__(self, settings: Settings, health_extra=None, install_signals: bool = True, announce: bool = True):
        self.settings = settings
        self.name = settings.name
        self.log = logging.getLogger(f"mobman.{self.name}")
        self.bus = Bus(settings.bus, name=self.name)
        self.health = Health()
        self.stopping = threading.Event()
        self._health_extra = health_extra
        self._install_signals = install_signals
        self._health_thread: threading.Thread | None = None
        self._announce_on_enter = announce
        self._token = None

    def announce(self) -> None:
        """Declare ``alive/<name>``. Do it once subscriptions are in place, so that
        whoever sees the token can rely on the node hearing it."""
        if self._token is None:
            self._token = self.bus.declare_token(f"alive/{self.name}")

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

    def health_report(self) -> dict:
        report = {"service": self.name, "time_mode": self.settings.time_mode, **self.health.snapshot()}
        report["drops"] = self.bus.drops.snapshot()
        if self._health_extra is not None:
            try:
                report.update(self._health_extra())
            except Exception:
                self.log.exception("health_extra failed")
        return report

    def _health_loop(self) -> None:
        while not self.stopping.wait(HEALTH_PERIOD_S):
            try:
                self.bus.publish(f"health/{self.name}", self.health_report())
            except Exception:  # the bus may be closing under us at shutdown
                if not self.stopping.is_set():
                    self.log.exception("health publish failed")


# --- service ------------------------------------------------------------------------
@dataclass(frozen=True)
class Input:
    """A declared input of a Service.

    lag: in lockstep, use the message stamped tick k - lag (so a loop can be
    closed without waiting on itself). required: in lockstep, the step waits for
    it. max_age: in realtime, seconds after which it is stale (default: three
    control periods).
    """

    lag: int = 0
    required: bool = True
    max_age: float | None = None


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

    def fresh(self, key: str) -> bool:
        return key in self.fresh_keys

    def all_fresh(self) -> bool:
        return all(k in self.fresh_keys for k in self.inputs)

    def stale(self) -> list[str]:
        return [k for k in self.inputs if k not in self.fresh_keys]


class Service:
    """Base of a controller service. Subclasses set ``name``, ``inputs`` and write ``step``."""

    name: str = "service"
    inputs: dict[str, Input] = {}

    @classmethod
    def add_arguments(cls, parser) -> None:
        """Add service-specific options (each defaults from MOBMAN_<OPTION>)."""

    def __init__(self, settings: Settings):
        self.settings = settings

    def step(self, ctx: StepContext) -> dict[str, dict]:
        raise NotImplementedError(f"{type(self).__name__} must implement step")

    def safe_outputs(self, ctx: StepContext) -> dict[str, dict]:
        """Outputs to send when ``step`` raised: override to command a ramped stop."""
        return {}

    def on_start(self, node: "Node") -> None:
        """Called once the node is open, before the inputs are subscribed (extra listeners go here)."""

    exit_code: int = 0  # what main_for returns after the loop ends

    def health_extra(self) -> dict:
        return {}


class ServiceRunner:
    """Runs a Service on a Node with the lockstep or periodic trigger."""

    def __init__(self, service: Service, node: Node):
        self.service = service
        self.node = node
        self.settings = node.settings
        self.mode = self.settings.time_mode
        self.period = 1.0 / self.settings.rate
        self.rng = np.random.default_rng(self.settings.seed)
        self._cv = threading.Condition()
        self._latest: dict[str, dict] = {}
        self._received_at: dict[str, float] = {}
        self._by_tick: dict[str, dict[int, dict]] = {k: {} for k in service.inputs}
        self._pending: deque[tuple[int, float, float, float]] = deque()  # (tick, stamp, dt, arrival)
        self._last_clock: dict | None = None
        self._last_clock_at = 0.0
        self._alive: set[str] = set()
        self._last_tick_done: int | None = None
        self._step_errors = 0
        # Inputs that did not come within the lockstep timeout: waited for only
        # ABSENT_WAIT_S from then on, until they show up again, so a dead producer
        # costs one timeout and not one per tick (the controllers then ramp down quickly).
        self._absent: set[str] = set()

    # callbacks: store and notify, nothing else
    def _on_input(self, key: str, msg: dict) -> None:
        now = time.monotonic()
        with self._cv:
            self._latest[key] = msg
            self._received_at[key] = now
            tick = msg.get("tick")
            if tick is not None and key in self._by_tick:
                self._by_tick[key][tick] = msg
            self._absent.discard(key)
            self._cv.notify()

    def _on_clock(self, _key: str, msg: dict) -> None:
        now = time.monotonic()
        with self._cv:
            if self._last_clock is not None and msg["tick"] < self._last_clock["tick"]:
                self._reset_ticks()  # the simulator restarted
            self._last_clock = msg
            self._last_clock_at = now
            if self.mode == "lockstep":
                self._pending.append((msg["tick"], msg["stamp"], msg["dt"], now))
            self._cv.notify()

    def _on_alive(self, suffix: str, alive: bool) -> None:
        name = suffix.split("/", 1)[1] if "/" in suffix else suffix
        with self._cv:
            (self._alive.add if alive else self._alive.discard)(name)

    def _reset_ticks(self) -> None:
        for buf in self._by_tick.values():
            buf.clear()
        self._pending.clear()
        self._last_tick_done = None

    def subscribe(self) -> None:
        bus = self.node.bus
        for key in self.service.inputs:
            bus.subscribe(key, self._on_input)
        bus.subscribe("clock", self._on_clock)
        bus.watch_liveliness("alive/*", self._on_alive)

    # lockstep ------------------------------------------------------------------
    def _missing(self, tick: int, waited: float) -> list[str]:
        """Required inputs of ``tick`` not yet here (absent ones only for ABSENT_WAIT_S)."""
        out = []
        for key, spec in self.service.inputs.items():
            if spec.required and (tick - spec.lag) >= 0 and (tick - spec.lag) not in self._by_tick[key]:
                if key in self._absent and waited >= ABSENT_WAIT_S:
                    continue
                out.append(key)
        return out

    def _lockstep_context(self, tick: int, stamp: float, dt: float) -> StepContext:
        inputs, fresh = {}, set()
        for key, spec in self.service.inputs.items():
            want = tick - spec.lag
            msg = self._by_tick[key].get(want)
            if msg is not None:
                fresh.add(key)
            elif not spec.required or want < 0:
                msg = self._latest.get(key)
                if msg is not None and msg.get("tick") is not None and msg["tick"] >= want - 3:
                    fresh.add(key)
            else:
                msg = self._latest.get(key)  # stale: the service sees what it had
            inputs[key] = msg
        # forget old ticks
        for key, spec in self.service.inputs.items():
            buf = self._by_tick[key]
            for t in [t for t in buf if t < tick - spec.lag - 4]:
                del buf[t]
        return StepContext(tick, stamp, dt, "lockstep", inputs, frozenset(fresh), frozenset(self._alive), self.rng)

    def _next_lockstep(self, timeout: float) -> StepContext | None:
        with self._cv:
            deadline = time.monotonic() + timeout
            while not self.node.stopping.is_set():
                while self._pending and self._last_tick_done is not None and self._pending[0][0] <= self._last_tick_done:
                    self._pending.popleft()
                if self._pending:
                    tick, stamp, dt, arrival = self._pending[0]
                    waited = time.monotonic() - arrival
                    missing = self._missing(tick, waited)
                    if not missing or waited >= self.settings.lockstep_timeout:
                        if missing:
                            self.node.health.count("lockstep_timeouts")
                            self._absent.update(missing)
                        self._pending.popleft()
                        self._last_tick_done = tick
                        return self._lockstep_context(tick, stamp, dt)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cv.wait(min(remaining, 0.02))
        return None

    # realtime ------------------------------------------------------------------
    def _realtime_context(self) -> StepContext:
        now = time.monotonic()
        with self._cv:
            inputs, fresh = {}, set()
            for key, spec in self.service.inputs.items():
                msg = self._latest.get(key)
                inputs[key] = msg
                max_age = spec.max_age if spec.max_age is not None else 3.0 * self.period
                if msg is not None and now - self._received_at[key] <= max_age:
                    fresh.add(key)
            clock = self._last_clock
            if clock is not None:
                tick, stamp = clock["tick"], clock["stamp"] + (now - self._last_clock_at)
            else:
                tick, stamp = None, time.time()
            alive = frozenset(self._alive)
        return StepContext(tick, stamp, self.period, "realtime", inputs, frozenset(fresh), alive, self.rng)

    # the loop ------------------------------------------------------------------
    def _run_step(self, ctx: StepContext) -> None:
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

    def run(self) -> None:
        self.service.on_start(self.node)
        self.subscribe()
        self.node.announce()
        stopping = self.node.stopping
        if self.mode == "lockstep":
            while not stopping.is_set():
                ctx = self._next_lockstep(timeout=0.2)
                if ctx is not None:
                    self._run_step(ctx)
        else:
            next_t = time.monotonic()
            while not stopping.is_set():
                self._run_step(self._realtime_context())
                next_t += self.period
                delay = next_t - time.monotonic()
                if delay < -self.period:
                    next_t = time.monotonic()  # fell far behind: do not burst to catch up
                    self.node.health.miss()
                elif delay > 0:
                    stopping.wait(delay)


def main_for(service_cls: type[Service], argv: list[str] | None = None) -> int:
    """Entry point of ``python -m services.<name>``: settings → objects → loop.

    Use as ``raise SystemExit(main_for(MyService))``. Exit code 0 after a clean
    stop, 2 for bad settings or input.
    """
    parser = build_parser(service_cls.name, service_cls.add_arguments, service_cls.__doc__)
    try:
        args = parser.parse_args(argv)
        settings = settings_from_args(service_cls.name, args)
    except SettingsError as exc:
        print(f"{service_cls.name}: {exc}", file=sys.stderr)
        return 2
    setup_logging(service_cls.name, settings.log_level)
    try:
        service = service_cls(settings)
    except MobmanError as exc:  # bad settings or a bad scenario file: refuse to start
        logging.getLogger(f"mobman.{service_cls.name}").error("%s", exc)
        return 2
    with Node(settings, health_extra=service.health_extra, announce=False) as node:
        ServiceRunner(service, node).run()
    return service.exit_code


def bridge_main(name: str, add_arguments, device_settings, run, argv: list[str] | None = None,
                description: str | None = None) -> int:
    """Entry point of a hardware bridge: runtime and device settings, then ``run(settings, device)``.

    ``device_settings(args)`` builds the device's typed settings (raising
    SettingsError on a bad value); ``run`` drives the device loop on a Node
    until SIGINT/SIGTERM. Exit code 0 after a clean stop, 2 for bad settings.
    """
    parser = build_parser(name, add_arguments, description)
    try:
        args = parser.parse_args(argv)
        settings = settings_from_args(name, args)
        device = device_settings(args)
    except SettingsError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return 2
    setup_logging(name, settings.log_level)
    run(settings, device)
    return 0
