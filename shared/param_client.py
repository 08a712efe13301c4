"""Client side of the services' run-time interface (shared/service_interface.py): state, list, get, set.

Used by ``mobman param``, ``mobman state``, ``mobman run --params`` and the tests; every call is one
Zenoh query on ``srv/<service>/state`` or ``srv/<service>/params`` (so an access-control rule on
those keys applies to it). Also the parameter file (``mobman param dump`` writes it, ``mobman run
--params`` reads it).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from shared import keys
from shared.exceptions import MobmanError
from shared.params import format_value

QUERY_TIMEOUT_S = 5.0


class ServiceQueryError(MobmanError):
    """A query that no service answered, or answered with a refusal (``reason`` then says why)."""

    def __init__(self, message: str, reason: str = "no_reply"):
        super().__init__(message)
        self.reason = reason


def _one(bus, key: str, request: dict, service: str, timeout: float) -> dict:
    replies = bus.query(key, request, timeout=timeout)
    if not replies:
        raise ServiceQueryError(f"{service} did not answer on {key} within {timeout:g} s (is it running?)")
    reply = replies[0]
    if not reply.get("ok"):
        raise ServiceQueryError(f"{service}: {reply.get('error', 'refused')}", reply.get("reason", "refused"))
    return reply


def state(bus, service: str, timeout: float = QUERY_TIMEOUT_S) -> dict:
    return _one(bus, keys.srv_state(service), {}, service, timeout)


def list_params(bus, service: str | None = None, timeout: float = QUERY_TIMEOUT_S) -> list[dict]:
    """The replies of one service (or of every service, ``None``), sorted by service name."""
    if service is not None:
        return [_one(bus, keys.srv_params(service), {"op": "list"}, service, timeout)]
    replies = [r for r in bus.query(keys.srv_params("*"), {"op": "list"}, timeout=timeout) if r.get("ok")]
    if not replies:
        raise ServiceQueryError(f"no service answered on {keys.srv_params('*')} within {timeout:g} s (is a run going?)")
    return sorted(replies, key=lambda r: r.get("service", ""))


def get_param(bus, service: str, name: str, timeout: float = QUERY_TIMEOUT_S) -> dict:
    return _one(bus, keys.srv_params(service), {"op": "get", "name": name}, service, timeout)["param"]


def set_params(bus, service: str, values: dict, at_tick: int | None = None, who: str = "",
               timeout: float = QUERY_TIMEOUT_S) -> dict:
    """One change of one or several parameters; the reply says the tick it applies at. Raises ServiceQueryError."""
    request = {"op": "set", "values": values, "at_tick": at_tick, "who": who}
    return _one(bus, keys.srv_params(service), request, service, timeout)


# --- the parameter file ------------------------------------------------------------------
@dataclass(frozen=True)
class FileChange:
    service: str
    values: dict
    tick: int | None  # None: before the first tick


def dump_toml(reply: dict) -> str:
    """A ``srv/<service>/params`` list reply as a parameter file (``mobman run --params`` reads it back)."""
    service = reply["service"]
    lines = [f"# mobman param dump {service} (at tick {reply.get('tick')})", f"[{service}]"]
    for p in reply["params"]:
        value = p["value"]
        text = repr(value) if isinstance(value, float) else format_value(value)
        lines.append(f"{p['name']} = {text}  # {p['unit']}; default {format_value(p['default'])}; {p['description']}")
    return "\n".join(lines) + "\n"


def load_param_file(path: str | Path, services: tuple[str, ...]) -> list[FileChange]:
    """The changes of a parameter file: ``[SERVICE]`` tables apply before the first tick; each ``[[at]]``
    (``tick``, ``service``, ``set = {name = value}``) at its tick. Raises ServiceQueryError (reason bad_file)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ServiceQueryError(f"{path}: {exc}", "bad_file") from exc
    changes = []
    for name, table in data.items():
        if name == "at":
            continue
        if name not in services or not isinstance(table, dict):
            raise ServiceQueryError(f"{path}: [{name}]: expected a table named after a service ({', '.join(services)})",
                                    "bad_file")
        if table:
            changes.append(FileChange(name, dict(table), None))
    at = data.get("at", [])
    if not isinstance(at, list):
        raise ServiceQueryError(f"{path}: 'at' must be an array of tables ([[at]])", "bad_file")
    for i, entry in enumerate(at):
        where = f"{path}: [[at]] #{i + 1}"
        if not isinstance(entry, dict) or set(entry) != {"tick", "service", "set"}:
            raise ServiceQueryError(f"{where}: expected exactly tick, service and set", "bad_file")
        tick, service, values = entry["tick"], entry["service"], entry["set"]
        if isinstance(tick, bool) or not isinstance(tick, int) or tick < 0:
            raise ServiceQueryError(f"{where}: tick {tick!r}: expected a tick number >= 0", "bad_file")
        if service not in services:
            raise ServiceQueryError(f"{where}: service {service!r}: expected one of {', '.join(services)}", "bad_file")
        if not isinstance(values, dict) or not values:
            raise ServiceQueryError(f"{where}: set must be a table of name = value", "bad_file")
        changes.append(FileChange(service, dict(values), tick))
    return changes
