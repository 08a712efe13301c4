"""Run-time parameters of a service: one declaration per parameter, validated changes applied at a tick.

* ``Param``: the declaration (name, type, unit, range, one-line description, and where the value lives
  in the service's frozen configuration objects: ``path`` like ``"control.params.competition.tau"``).
* ``ParamSet``: the current values of a service's parameters on its live configuration; ``propose``
  validates a change of one or several parameters against the values they will meet (type, range,
  the cross-parameter rules that the configuration dataclasses check in ``__post_init__``) and queues
  it for a tick; ``apply_due(tick)`` swaps in the new configuration objects at the tick boundary,
  atomically (all of a change or nothing). Never mid-step: the runtime calls it before ``step``.

The range of a parameter is a hard bound: ``propose`` refuses any value outside it. Parameters marked
``safety`` (speed and acceleration limits, safety distances) have the robot's limits as their bound,
so no set can make the robot faster than its datasheet or closer to obstacles than allowed.

A configuration object is a frozen dataclass or a NamedTuple; a new value is put in with
``dataclasses.replace`` / ``_replace``, so the object's own checks run on every change.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from shared.exceptions import MobmanError

KINDS = ("float", "int", "bool")


class ParamError(MobmanError):
    """A refused parameter change: ``reason`` is a stable label, the message says what and why."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Param:
    """A run-time parameter of a service.

    Attributes:
        name: unique within the service, e.g. ``tau_competition``.
        path: attribute path from the service object to the value (frozen dataclasses / NamedTuples).
        kind: ``float``, ``int`` or ``bool``.
        unit: SI unit, ``-`` when none.
        lo, hi: inclusive hard bounds (ignored for bool).
        description: one line; the paper's equation where there is one ("Eq. 3").
        safety: a limit that keeps the robot safe (its bound is the robot's datasheet limit).
    """

    name: str
    path: str
    kind: str
    unit: str
    lo: float
    hi: float
    description: str
    safety: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"param {self.name}: kind {self.kind!r}, expected one of {KINDS}")
        if self.kind != "bool" and not self.lo <= self.hi:
            raise ValueError(f"param {self.name}: range [{self.lo}, {self.hi}] is empty")

    def check(self, value: Any) -> float | int | bool:
        """The value as this parameter's type. Raises ParamError (wrong_type, out_of_range)."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ParamError("wrong_type", f"{self.name}: expected true or false, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError("wrong_type", f"{self.name}: expected a{'n integer' if self.kind == 'int' else ' number'}, "
                                           f"got {value!r}")
        if self.kind == "int":
            if isinstance(value, float):
                if not value.is_integer():
                    raise ParamError("wrong_type", f"{self.name}: expected an integer, got {value!r}")
                value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParamError("wrong_type", f"{self.name}: expected a finite number, got {value!r}")
        if not self.lo <= value <= self.hi:
            bound = "hard bound" if self.safety else "range"
            raise ParamError("out_of_range", f"{self.name}={value:g} {self.unit} is outside its {bound} "
                                             f"[{self.lo:g}, {self.hi:g}]")
        return value

    def describe(self, default, current) -> dict:
        """The parameter as ``srv/<service>/params`` lists it."""
        out = {"name": self.name, "type": self.kind, "unit": self.unit, "default": default, "value": current,
               "description": self.description, "safety": self.safety}
        if self.kind != "bool":
            out["min"], out["max"] = self.lo, self.hi
        return out


def read_path(root: Any, path: str):
    obj = root
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _replaced(obj: Any, parts: list[str], value: Any) -> Any:
    """A copy of ``obj`` with the attribute at ``parts`` set to ``value`` (its checks run)."""
    head = parts[0]
    new = value if len(parts) == 1 else _replaced(getattr(obj, head), parts[1:], value)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(obj, **{head: new})
    if hasattr(obj, "_replace"):  # a NamedTuple
        return obj._replace(**{head: new})
    raise TypeError(f"cannot replace {head!r} in a {type(obj).__name__}")


def with_values(root: Any, params: Mapping[str, Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """The new top-level attributes of ``root`` with ``values`` put in. Raises ParamError (rule) when a
    configuration object refuses the combination (its cross-parameter checks)."""
    tops: dict[str, Any] = {}
    for name, value in values.items():
        head, *rest = params[name].path.split(".")
        current = tops.get(head, getattr(root, head))
        try:
            tops[head] = _replaced(current, rest, value) if rest else value
        except (MobmanError, ValueError, TypeError) as exc:
            raise ParamError("rule", f"refused by a rule between parameters: {exc}") from exc
    return tops


@dataclass(frozen=True)
class Change:
    """An accepted change: applies at the first tick >= ``tick`` (None: the next step)."""

    values: dict
    tick: int | None
    who: str
    seq: int


Rule = Callable[[Mapping[str, Any]], str | None]


class ParamSet:
    """The parameters of one service on its live configuration (``root``: the service object).

    Thread-safe: the Zenoh callbacks ``listing``/``get``/``propose`` and the loop's ``apply_due`` share one lock.
    ``rules``: extra cross-parameter checks over the full value map (name -> value); a rule returns a
    reason to refuse, or None.
    """

    def __init__(self, root: Any, params: Iterable[Param], rules: Iterable[Rule] = ()):
        self.root = root
        self.params: dict[str, Param] = {}
        for p in params:
            if p.name in self.params:
                raise ValueError(f"parameter {p.name} declared twice")
            read_path(root, p.path)  # a wrong path fails at start-up, not at the first set
            self.params[p.name] = p
        self.rules = tuple(rules)
        self.defaults = self.values()
        self._pending: list[Change] = []
        self._lock = threading.Lock()
        self._seq = 0

    def values(self) -> dict[str, Any]:
        return {name: _plain(read_path(self.root, p.path)) for name, p in self.params.items()}

    def listing(self) -> list[dict]:
        with self._lock:
            current = self.values()
        return [p.describe(self.defaults[n], current[n]) for n, p in self.params.items()]

    def get(self, name: str) -> dict:
        if name not in self.params:
            raise ParamError("unknown", f"no parameter {name!r}; known: {', '.join(self.params)}")
        with self._lock:
            return self.params[name].describe(self.defaults[name], _plain(read_path(self.root, self.params[name].path)))

    def _validate(self, values: Mapping[str, Any], base: Mapping[str, Any]) -> dict[str, Any]:
        if not values:
            raise ParamError("empty", "no parameter given")
        unknown = [n for n in values if n not in self.params]
        if unknown:
            raise ParamError("unknown", f"no parameter {', '.join(map(repr, unknown))}; known: {', '.join(self.params)}")
        checked = {n: self.params[n].check(v) for n, v in values.items()}
        merged = dict(base) | checked
        for rule in self.rules:
            reason = rule(merged)
            if reason:
                raise ParamError("rule", reason)
        with_values(self.root, self.params, merged)  # the configuration objects' own checks
        return checked

    def propose(self, values: Mapping[str, Any], tick: int | None, who: str) -> Change:
        """Validate a change against the values it will meet (the current ones with every pending change)
        and queue it. Raises ParamError; then nothing is queued."""
        with self._lock:
            base = self.values()
            for change in sorted(self._pending, key=_order):
                if tick is None or (change.tick is not None and change.tick <= tick):
                    base.update(change.values)
            checked = self._validate(values, base)
            self._seq += 1
            change = Change(checked, tick, who, self._seq)
            self._pending.append(change)
            return change

    def apply_due(self, tick: int | None) -> list[dict]:
        """Apply every pending change due at ``tick`` (in tick, then arrival order); the events, one per change:
        who, values old -> new, the tick. A change that a rule refuses now (after an earlier one) is dropped,
        with ``refused`` in its event."""
        with self._lock:
            due = [c for c in self._pending if c.tick is None or tick is None or c.tick <= tick]
            if not due:
                return []
            self._pending = [c for c in self._pending if c not in due]
            events = []
            for change in sorted(due, key=_order):
                old = self.values()
                event = {"who": change.who, "tick": tick, "requested_tick": change.tick, "seq": change.seq,
                         "changes": {n: {"old": old[n], "new": v} for n, v in change.values.items()}}
                try:
                    self._validate(change.values, old)
                    for attr, obj in with_values(self.root, self.params, old | change.values).items():
                        setattr(self.root, attr, obj)
                except ParamError as exc:
                    event["refused"] = str(exc)
                events.append(event)
            return events

    def pending(self) -> list[dict]:
        with self._lock:
            return [{"values": dict(c.values), "tick": c.tick, "who": c.who} for c in self._pending]


def _order(change: Change) -> tuple[float, int]:
    return (-math.inf if change.tick is None else change.tick, change.seq)


def _plain(value: Any) -> Any:
    """numpy scalars as Python numbers (msgpack and TOML take these)."""
    if hasattr(value, "item") and not isinstance(value, (bool, int, float)):
        return value.item()
    return value


def format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def parse_value(text: str) -> Any:
    """A value from the command line: true/false, an integer, a number; else the text (the service refuses it)."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def table_rows(params: Iterable[Param], defaults: Mapping[str, Any]) -> list[str]:
    """The Markdown rows of a service's parameters (docs/parameters.md, generated part)."""
    rows = ["| name | type | unit | range | default | description |", "|---|---|---|---|---|---|"]
    for p in params:
        rng = "—" if p.kind == "bool" else f"{format_value(p.lo)} … {format_value(p.hi)}"
        if p.safety:
            rng += " (hard bound)"
        rows.append(f"| `{p.name}` | {p.kind} | {p.unit} | {rng} | {format_value(_plain(defaults[p.name]))} | "
                    f"{p.description} |")
    return rows
