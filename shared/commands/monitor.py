"""``mobman monitor [KEYEXPR]``: live view of the key space — rates, bandwidth, sizes, ages, publishers,
service liveliness and health, and the Zenoh topology from the router's admin space.

``--once --json`` collects for ``--duration`` seconds and prints one snapshot as
JSON (schema in docs/monitoring.md). The subscriber callback only appends to a
deque; statistics, decoding and printing happen on the main thread.

Who publishes a key: the project's bus puts the publishing service's name in
every sample's attachment (zenoh-python 1.10 gives ``sample.source_info`` =
None unless the publisher sets it, and the bus does not), and the router's
admin space lists, per declared publisher, the zids of the sessions behind it;
the zids are tied to service names through the liveliness tokens they hold.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import zenoh

from shared import codec
from shared.bus import DEFAULT_ENDPOINT, MODES, BusSettings, bus_settings_from_args
from shared.exceptions import DecodeError, SettingsError
from shared.keystats import KeyWindow

DEFAULT_KEYEXPR = "mobman/**"
ADMIN_KEYEXPR = "@/**"
ANSI_HOME_CLEAR = "\x1b[H\x1b[2J"


# --- helpers shared by the monitoring commands (monitor, echo, record, replay) ----------
def add_connection_arguments(parser: argparse.ArgumentParser) -> None:
    """--connect/--mode/--robot/--zenoh-config, as the bus layers them (file → env → command line)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--connect",
        action="append",
        help=f"endpoint of a router or peer (default {DEFAULT_ENDPOINT}, the one `mobman run` listens on; env ZENOH_CONNECT)",
    )
    g.add_argument("--mode", choices=MODES, help="zenoh session mode (default client; env ZENOH_MODE)")
    g.add_argument("--robot", help="robot name for keys given without the mobman/<robot>/ prefix (env MOBMAN_ROBOT)")
    g.add_argument("--zenoh-config", help="zenoh json5 config file, the bottom layer (env ZENOH_CONFIG)")


def connection_settings(args: argparse.Namespace, env=None) -> BusSettings:
    """BusSettings for a tool session: a client of ``DEFAULT_ENDPOINT`` unless told otherwise.

    Raises:
        SettingsError: invalid mode, robot name or config.
    """
    env = os.environ if env is None else env
    settings = bus_settings_from_args(args, env)
    if not getattr(args, "mode", None) and not env.get("ZENOH_MODE"):
        settings.mode = "client"  # a tool joins a running system; it routes nothing
    if not settings.connect and not settings.config_file:
        settings.connect = [DEFAULT_ENDPOINT]
    return settings


def resolve_keyexpr(expr: str, robot: str) -> str:
    """A key expression as typed by a user: ``sensor/odom`` → ``mobman/<robot>/sensor/odom``.

    Expressions that already start with ``mobman/`` or ``@/`` (the admin space) are kept.

    Raises:
        SettingsError: the expression is not a valid Zenoh key expression.
    """
    expr = expr.strip()
    full = expr if expr.startswith(("mobman/", "@/")) or expr in ("mobman", "**") else f"mobman/{robot}/{expr}"
    try:
        zenoh.KeyExpr(full)
    except zenoh.ZError as exc:
        raise SettingsError(f"invalid key expression {expr!r}: {exc}") from None
    return full


def attachment_name(attachment: bytes | None) -> str | None:
    """The publisher name a sample's attachment carries ('name' or 'name@zid'), or None."""
    if not attachment:
        return None
    try:
        text = attachment.decode("utf-8")
    except UnicodeDecodeError:
        return None
    return text.split("@", 1)[0] if text.isprintable() else None


def parse_alive_key(key: str) -> tuple[str, str] | None:
    """``mobman/<robot>/alive/<service>`` → (robot, service); None for anything else."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == "mobman" and parts[2] == "alive":
        return parts[1], parts[3]
    return None


def liveliness_keyexpr(keyexpr: str) -> str:
    """Liveliness tokens to watch for a monitored expression: the same robot(s), ``alive/*``."""
    parts = keyexpr.split("/")
    robot = parts[1] if len(parts) >= 2 and parts[0] == "mobman" and parts[1] != "**" else "*"
    return f"mobman/{robot}/alive/*"


# --- admin space (pure parsing) ------------------------------------------------------------
def parse_admin(replies: Iterable[tuple[str, bytes]]) -> dict:
    """Turn ``@/**`` replies (key, payload) into a topology summary.

    Returns a dict: ``nodes`` (routers/peers with their locators, version and
    sessions with links), ``tokens``/``publishers``/``subscribers`` (key
    expression → zids of the sessions behind it), ``linkstate`` (dot graphs),
    ``replies`` (count) and ``unparsed`` (keys whose payload was not JSON).
    """
    topo: dict[str, Any] = {"nodes": [], "tokens": {}, "publishers": {}, "subscribers": {}, "linkstate": {}, "replies": 0, "unparsed": []}
    entity_kinds = {"token": "tokens", "publisher": "publishers", "subscriber": "subscribers"}
    for key, payload in replies:
        topo["replies"] += 1
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != "@":
            continue
        zid, role = parts[1], parts[2]
        if len(parts) >= 5 and parts[3] == "linkstate":
            topo["linkstate"][f"{zid}/{'/'.join(parts[4:])}"] = payload.decode("utf-8", "replace")
            continue
        if len(parts) >= 5 and parts[3] == "metrics" or (len(parts) == 4 and parts[3] == "metrics"):
            continue  # gzip'd openmetrics text; not shown
        try:
            body = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            topo["unparsed"].append(key)
            continue
        if role in ("router", "peer") and len(parts) == 3 and isinstance(body, dict):
            topo["nodes"].append(_node_summary(zid, role, body))
        elif role in ("router", "peer") and len(parts) >= 5 and parts[3] in entity_kinds and isinstance(body, dict):
            entity_key = "/".join(parts[4:])
            zids = [z for kind in ("clients", "peers") for z in body.get(kind, []) or []]
            if not zids:
                zids = list(body.get("routers", []) or [])
            bucket = topo[entity_kinds[parts[3]]].setdefault(entity_key, [])
            bucket.extend(z for z in zids if z not in bucket)
    return topo


def _node_summary(zid: str, role: str, body: dict) -> dict:
    sessions = []
    for s in body.get("sessions", []) or []:
        links = [f"{link.get('src')} -> {link.get('dst')}" for link in s.get("links", []) or [] if isinstance(link, dict)]
        sessions.append({"zid": s.get("peer"), "whatami": s.get("whatami"), "links": links})
    return {
        "zid": body.get("zid", zid),
        "whatami": role,
        "locators": body.get("locators", []),
        "version": str(body.get("version", "")).split(" ")[0],
        "sessions": sessions,
    }


def services_by_zid(topology: dict) -> dict[str, list[str]]:
    """zid → names of the services whose liveliness token that session declared."""
    out: dict[str, list[str]] = {}
    for key, zids in topology.get("tokens", {}).items():
        parsed = parse_alive_key(key)
        if parsed is None:
            continue
        for zid in zids:
            out.setdefault(zid, [])
            if parsed[1] not in out[zid]:
                out[zid].append(parsed[1])
    return out


def query_topology(session: zenoh.Session, timeout_s: float = 1.0) -> dict:
    """Ask the admin space (``@/**``) of every reachable router/peer and parse the replies."""
    replies = []
    errors = []
    for reply in session.get(ADMIN_KEYEXPR, timeout=timeout_s):
        if reply.ok is not None:
            replies.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        else:
            errors.append(reply.err.payload.to_bytes().decode("utf-8", "replace"))
    topo = parse_admin(replies)
    topo["errors"] = errors
    topo["local_zid"] = str(session.info.zid())
    topo["routers_connected"] = [str(z) for z in session.info.routers_zid()]
    topo["peers_connected"] = [str(z) for z in session.info.peers_zid()]
    return topo


# --- the monitor's state ---------------------------------------------------------------
class KeyMonitor:
    """Per-key statistics, liveliness and health, fed by Zenoh callbacks, read by one main thread.

    Callbacks (``on_sample``, ``on_alive``) only append to a deque; ``drain``
    (main thread) moves the pending samples into the per-key windows.
    """

    def __init__(self, window_s: float = 2.0, clock=time.monotonic):
        self.window_s = window_s
        self._clock = clock
        self._pending: deque = deque()
        self.windows: dict[str, KeyWindow] = {}
        self.publishers: dict[str, set[str]] = {}
        self.health: dict[str, dict] = {}
        self.health_errors: dict[str, str] = {}
        self.alive: dict[str, bool] = {}
        self.samples = 0
        self.start()

    def start(self) -> None:
        """Mark the start of watching (after the subscriptions exist): CPU and ``started`` count from here."""
        self._cpu0 = time.process_time()
        self._wall0 = self._clock()
        self.started = time.time()

    # callbacks: keep them short (zenoh threads)
    def on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        attachment = sample.attachment
        health = sample.payload.to_bytes() if "/health/" in key else None
        self._pending.append(
            ("s", self._clock(), key, len(sample.payload), attachment.to_bytes() if attachment is not None else None, health)
        )

    def on_alive(self, sample: zenoh.Sample) -> None:
        self._pending.append(("a", self._clock(), str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, None, None))

    def drain(self) -> int:
        """Fold pending callback records into the statistics; returns how many were folded."""
        n = 0
        while True:
            try:
                kind, t, key, value, attachment, health = self._pending.popleft()
            except IndexError:
                return n
            n += 1
            if kind == "a":
                self.alive[key] = bool(value)
                continue
            self.samples += 1
            window = self.windows.get(key)
            if window is None:
                window = self.windows[key] = KeyWindow(self.window_s)
            window.add(t, value)
            name = attachment_name(attachment)
            if name:
                self.publishers.setdefault(key, set()).add(name)
            if health is not None:
                try:
                    self.health[key] = codec.decode(health)
                    self.health_errors.pop(key, None)
                except DecodeError as exc:
                    self.health_errors[key] = str(exc)

    def snapshot(self, topology: dict | None = None) -> dict:
        """One JSON-able picture of everything seen (see docs/monitoring.md for the schema)."""
        self.drain()
        now = self._clock()
        zid_names = services_by_zid(topology or {})
        admin_publishers = (topology or {}).get("publishers", {})
        keys = {}
        for key in sorted(self.windows):
            st = self.windows[key].stats(now)
            zids = sorted({z for expr, zs in admin_publishers.items() if _includes(expr, key) for z in zs})
            keys[key] = {
                "rate_hz": round(st.rate_hz, 3),
                "bandwidth_Bps": round(st.bandwidth_Bps, 1),
                "size_mean_B": round(st.size_mean, 1),
                "size_max_B": st.size_max,
                "age_s": round(st.age_s, 3),
                "count": st.count,
                "total": st.total,
                "publishers": sorted(self.publishers.get(key, ())),
                "publisher_zids": zids,
                "publisher_services": sorted({n for z in zids for n in zid_names.get(z, [])}),
            }
        services = self._services(topology or {}, zid_names)
        wall = max(now - self._wall0, 1e-9)
        cpu = time.process_time() - self._cpu0
        return {
            "started": self.started,
            "time": time.time(),
            "window_s": self.window_s,
            "keys": keys,
            "services": services,
            "topology": topology,
            "monitor": {"samples": self.samples, "cpu_s": round(cpu, 4), "wall_s": round(wall, 3), "cpu_percent": round(100.0 * cpu / wall, 2)},
        }

    def _services(self, topology: dict, zid_names: dict[str, list[str]]) -> list[dict]:
        entries: dict[tuple[str, str], dict] = {}
        for key, alive in self.alive.items():
            parsed = parse_alive_key(key)
            if parsed:
                entries[parsed] = {"robot": parsed[0], "service": parsed[1], "alive": alive, "health": None, "zids": []}
        for key, report in self.health.items():
            parts = key.split("/")
            if len(parts) == 4 and parts[0] == "mobman" and parts[2] == "health":
                ident = (parts[1], parts[3])
                entry = entries.setdefault(ident, {"robot": ident[0], "service": ident[1], "alive": False, "health": None, "zids": []})
                entry["health"] = report
        for zid, names in zid_names.items():
            for (_robot, service), entry in entries.items():
                if service in names and zid not in entry["zids"]:
                    entry["zids"].append(zid)
        return [entries[k] for k in sorted(entries)]


def _includes(expr: str, key: str) -> bool:
    try:
        return zenoh.KeyExpr(expr).includes(zenoh.KeyExpr(key))
    except zenoh.ZError:
        return False


# --- rendering (pure) ------------------------------------------------------------------
def _human_rate(bps: float) -> str:
    for unit, scale in (("MB/s", 1e6), ("kB/s", 1e3)):
        if bps >= scale:
            return f"{bps / scale:.1f} {unit}"
    return f"{bps:.0f} B/s"


def render_table(snapshot: dict) -> str:
    """The live view as text: keys, then services, then topology."""
    lines = [f"mobman monitor — {time.strftime('%H:%M:%S', time.localtime(snapshot['time']))}  (window {snapshot['window_s']:.1f} s)", ""]
    lines.append(f"{'KEY':<44} {'RATE Hz':>8} {'BANDWIDTH':>11} {'SIZE B':>8} {'AGE s':>7}  FROM")
    for key, k in snapshot["keys"].items():
        who = ",".join(k["publishers"] or k["publisher_services"]) or "?"
        lines.append(f"{key:<44} {k['rate_hz']:>8.1f} {_human_rate(k['bandwidth_Bps']):>11} {k['size_mean_B']:>8.0f} {k['age_s']:>7.2f}  {who}")
    if not snapshot["keys"]:
        lines.append("  (no samples yet)")
    lines += ["", f"{'SERVICE':<28} {'ALIVE':<6} {'LOOP Hz':>8} {'p99 ms':>8} {'MISSES':>7}  DROPS"]
    for s in snapshot["services"]:
        h = s["health"] or {}
        drops = h.get("drops") or {}
        drop_text = ",".join(f"{r}={n}" for r, n in sorted(drops.items())) if isinstance(drops, dict) else str(drops)
        lines.append(
            f"{s['robot'] + '/' + s['service']:<28} {'yes' if s['alive'] else 'NO':<6} {_num(h.get('loop_rate_hz')):>8} "
            f"{_num(h.get('compute_p99_ms')):>8} {_num(h.get('deadline_misses'), '.0f'):>7}  {drop_text or '-'}"
        )
    topo = snapshot.get("topology") or {}
    lines += ["", "TOPOLOGY"]
    for node in topo.get("nodes", []):
        lines.append(f"  {node['whatami']} {node['zid']} {','.join(node['locators'])} {node['version']}")
        for s in node["sessions"]:
            lines.append(f"    {s['whatami']:<7} {s['zid']}  {'; '.join(s['links'])}")
    if not topo.get("nodes"):
        lines.append("  (no admin space answered: is the router running with the admin space enabled?)")
    m = snapshot["monitor"]
    lines += ["", f"monitor: {m['samples']} samples, CPU {m['cpu_percent']:.1f} %"]
    return "\n".join(lines)


def _num(value, fmt: str = ".1f") -> str:
    return format(value, fmt) if isinstance(value, (int, float)) and not isinstance(value, bool) else "-"


# --- entry point -----------------------------------------------------------------------
def run_monitor(args: argparse.Namespace) -> int:
    try:
        settings = connection_settings(args)
        keyexpr = resolve_keyexpr(args.keyexpr, settings.robot)
    except SettingsError as exc:
        print(f"mobman monitor: {exc}", file=sys.stderr)
        return 2
    window = args.duration + 1.0 if args.once else args.window
    monitor = KeyMonitor(window_s=window)
    try:
        session = zenoh.open(settings.zenoh_config())
    except zenoh.ZError as exc:
        print(f"mobman monitor: cannot open a zenoh session ({settings.mode}, {settings.connect}): {exc}", file=sys.stderr)
        return 2
    with session:
        session.declare_subscriber(keyexpr, monitor.on_sample)
        session.liveliness().declare_subscriber(liveliness_keyexpr(keyexpr), monitor.on_alive, history=True)
        monitor.start()
        try:
            if args.once:
                time.sleep(args.duration)
                snap = monitor.snapshot(query_topology(session, args.admin_timeout))
                print(json.dumps(snap, default=str) if args.json else render_table(snap), flush=True)
                return 0
            topology = query_topology(session, args.admin_timeout)
            last_topology = time.monotonic()
            while True:
                time.sleep(args.interval)
                if time.monotonic() - last_topology > args.topology_every:
                    topology = query_topology(session, args.admin_timeout)
                    last_topology = time.monotonic()
                sys.stdout.write(ANSI_HOME_CLEAR + render_table(monitor.snapshot(topology)) + "\n")
                sys.stdout.flush()
        except KeyboardInterrupt:
            return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("keyexpr", nargs="?", default=DEFAULT_KEYEXPR, help=f"key expression to watch (default {DEFAULT_KEYEXPR})")
    parser.add_argument("--once", action="store_true", help="collect for --duration seconds, print one snapshot, exit")
    parser.add_argument("--json", action="store_true", help="with --once: print the snapshot as one JSON line")
    parser.add_argument("--duration", type=float, default=3.0, help="with --once: seconds to collect (default 3)")
    parser.add_argument("--window", type=float, default=2.0, help="live view: statistics window in s (default 2)")
    parser.add_argument("--interval", type=float, default=1.0, help="live view: refresh period in s (default 1)")
    parser.add_argument("--topology-every", type=float, default=5.0, help="live view: admin-space query period in s (default 5)")
    parser.add_argument("--admin-timeout", type=float, default=1.0, help="timeout of the @/** query in s (default 1)")
    add_connection_arguments(parser)


def register(subparsers) -> None:
    p = subparsers.add_parser("monitor", help="live view of keys (rate, bandwidth, age, publisher), liveliness, health, topology")
    add_arguments(p)
    p.set_defaults(func=run_monitor)


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m shared.commands.monitor")
    add_arguments(_parser)
    raise SystemExit(run_monitor(_parser.parse_args()))
