"""A process's run-time interface on the bus: its state and its parameters (docs/architecture.md, "Service interface").

* ``srv/<service>/state`` (queryable): ``{"ok", "service", "tick", "state"}`` — what the process says
  of itself now (``state_fn``).
* ``srv/<service>/params`` (queryable): ``{"op": "list"}`` (the default), ``{"op": "get", "name"}``,
  ``{"op": "set", "values": {name: value}, "at_tick": N or null, "who": str}``. A set is validated in
  the callback (cheap, pure) and answered at once: accepted with the tick it applies at, or refused
  with the reason (then nothing changes). The loop applies it at that tick's boundary (``apply_due``),
  before the step, never mid-step.
* ``srv/<service>/params/events`` (publication): every applied change — who, old → new, the tick.

Sets go only through the ``params`` queryable, so an access-control rule on that key decides who
may set. In lockstep a set without ``at_tick`` applies at the tick after the one being stepped;
a named tick that has already been stepped is refused (a run with changes stays deterministic only
if every change applies at a tick it names).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from shared import keys
from shared.params import ParamError, ParamSet

log = logging.getLogger("mobman.params")


class ServiceInterface:
    """The queryables of one process. ``declare(bus)`` once the node is open; ``apply_due(tick)`` from its loop."""

    def __init__(self, name: str, params: ParamSet | None, state_fn: Callable[[], dict]):
        self.name = name
        self.params = params
        self.state_fn = state_fn
        self.bus = None
        self._lock = threading.Lock()
        self.tick: int | None = None  # the tick being (or last) stepped
        self.stamp: float | None = None
        self.applied: list[dict] = []  # every applied change, for the process's own log and health

    def declare(self, bus) -> None:
        self.bus = bus
        bus.declare_queryable(keys.srv_state(self.name), self._on_state)
        bus.declare_queryable(keys.srv_params(self.name), self._on_params)

    # callbacks: read, validate, queue; nothing blocks ---------------------------------
    def _on_state(self, _request: dict, _who: str) -> dict:
        with self._lock:
            tick, stamp = self.tick, self.stamp
        return {"ok": True, "service": self.name, "tick": tick, "stamp": stamp, "state": self.state_fn()}

    def _on_params(self, request: dict, who: str) -> dict:
        op = request.get("op", "list")
        base = {"service": self.name, "tick": self.tick}
        if self.params is None:
            return base | {"ok": op == "list", "params": [], "error": "" if op == "list" else f"{self.name} has no parameters"}
        try:
            if op == "list":
                return base | {"ok": True, "params": self.params.listing(), "pending": self.params.pending()}
            if op == "get":
                return base | {"ok": True, "param": self.params.get(str(request.get("name", "")))}
            if op == "set":
                return base | self._set(request, who)
        except ParamError as exc:
            return base | {"ok": False, "reason": exc.reason, "error": str(exc)}
        return base | {"ok": False, "reason": "bad_request", "error": f"op {op!r}: expected list, get or set"}

    def _set(self, request: dict, who: str) -> dict:
        values = request.get("values")
        if not isinstance(values, dict):
            raise ParamError("bad_request", "set needs values: a map of name -> value")
        at = request.get("at_tick")
        if at is not None and (isinstance(at, bool) or not isinstance(at, int) or at < 0):
            raise ParamError("bad_request", f"at_tick {at!r}: expected a tick number >= 0")
        with self._lock:
            now = self.tick
            if at is not None and now is not None and at <= now:
                raise ParamError("past_tick", f"tick {at} has been stepped already (now at tick {now})")
            tick = at if at is not None else (None if now is None else now + 1)
            change = self.params.propose(values, tick, str(request.get("who") or who or "unknown"))
        log.info("%s: accepted %s from %s, applies at tick %s", self.name, change.values, change.who,
                 "first" if tick is None else tick)
        return {"ok": True, "accepted": change.values, "applies_at_tick": tick, "seq": change.seq}

    # the loop --------------------------------------------------------------------------
    def apply_due(self, tick: int | None, stamp: float | None = None) -> list[dict]:
        """At the boundary before stepping ``tick``: apply what is due, publish one event per change."""
        with self._lock:
            self.tick, self.stamp = tick, stamp
        if self.params is None:
            return []
        events = self.params.apply_due(tick)
        for event in events:
            event["service"] = self.name
            self.applied.append(event)
            if "refused" in event:
                log.warning("%s: change from %s refused at tick %s: %s", self.name, event["who"], tick, event["refused"])
            else:
                log.info("%s: tick %s: %s (from %s)", self.name, tick,
                         ", ".join(f"{n} {c['old']} -> {c['new']}" for n, c in event["changes"].items()), event["who"])
            if self.bus is not None:
                self.bus.publish(keys.srv_param_events(self.name), event, tick=tick)
        return events
