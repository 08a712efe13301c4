"""Command authority: each key has rightful publishers, and only their sessions are heard.

The table (docs/architecture.md, "Who may publish what") is written once, here. Every
process's session announces itself twice: ``alive/<service>`` (as before, for the
supervisor and the tools) and ``alive/<service>/<zid>``, the *authority token*, which
names the Zenoh session id that holds the service. Every message the Bus publishes
carries that session id in its header (``src``). A consumer's Bus keeps, from the
authority tokens it sees, which session holds which service, and drops (counted as
``unauthorised``) any message on a key with a rightful publisher whose ``src`` is not
a session holding one of the key's rightful services.

Zenoh 1.x (zenoh-python 1.10) gives a sample a ``source_info`` only when the publisher
sets it, and liveliness samples carry none, so the session id travels in the payload
and in the token key. Both can be written by anyone who can reach the router: this
stops a stray or misconfigured client, a replayed recording and a second instance of a
service, but only the access control (deploy/zenoh/tls-acl: each identity may declare
only its own ``alive/<service>/**`` and publish only its own keys) makes it unforgeable.

Policy, for one key:
* no rightful publisher (``rightful`` is None: ``srv/``, free keys): accepted;
* none of its rightful services has ever held a token ("unclaimed": a standalone
  service driven by a test or a tool): accepted;
* otherwise accepted only from the session holding the service's token: the first
  session that declared it, while its token lasts (and GRACE_S after: its last messages may
  arrive after its token went; a newcomer's first ones before its token came, so a message
  from a session holding no token at all waits GRACE_S for it before it is judged). A second session declaring the same
  service is a *conflict*: counted, never heard, and reported (the coordinator's
  supervisor stops the robot when a commander is in conflict). Once a claimed service
  has no holder (it died), its keys are heard from nobody.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

from shared import keys
from shared import processes as proc

# Exact keys and their rightful publishers (the sensors: the simulator or that sensor's bridge).
RIGHTFUL: dict[str, tuple[str, ...]] = {
    keys.CLOCK: (proc.SIM,),
    keys.ODOM: (proc.SIM, "segway_rmp"),
    keys.SCAN: (proc.SIM, "sick_lms"),
    keys.JOINTS: (proc.SIM, "kuka_fri"),
    keys.CAMERA: (proc.SIM, "camera"),
    keys.GRIPPER: (proc.SIM, "schunk_pg70"),
    keys.TRUTH_STATE: (proc.SIM,),
    keys.TRUTH_EVENTS: (proc.SIM,),
    keys.POSE: (proc.LOCALIZATION,),
    keys.MARKER: (proc.PERCEPTION,),
    keys.WEIGHTS: (proc.COORDINATOR,),
    keys.PLAN: (proc.COORDINATOR,),
    keys.ROUTE: (proc.PLATFORM_CONTROL,),
    keys.CMD_WHEELS: (proc.PLATFORM_CONTROL,),
    keys.CMD_ARM: (proc.ARM_CONTROL,),
    keys.CMD_GRIPPER: (proc.COORDINATOR,),
}
# Prefixes: everything under them belongs to these services.
RIGHTFUL_PREFIXES: dict[str, tuple[str, ...]] = {
    "coord/": (proc.COORDINATOR,),
    "sensor/": (proc.SIM, *proc.BRIDGES),
    "truth/": (proc.SIM,),
    "cmd/": (),  # a command key not in the table has no rightful publisher: nobody is heard
}
# The services whose commands move the robot: a conflict on one of them stops it.
COMMANDERS = (proc.PLATFORM_CONTROL, proc.ARM_CONTROL, proc.COORDINATOR)
UNAUTHORISED = "unauthorised"
GRACE_S = 0.5  # s a message from a session without any token waits for that session's token
MAX_PENDING_PER_SESSION = 256
MAX_PENDING_SESSIONS = 16


def rightful(suffix: str) -> tuple[str, ...] | None:
    """The services that may publish ``suffix``; None for a key anyone may publish.

    ``health/<svc>``, ``telemetry/<svc>/…`` and ``alive/<svc>`` belong to ``<svc>``.
    """
    if suffix in RIGHTFUL:
        return RIGHTFUL[suffix]
    head, _, rest = suffix.partition("/")
    if head in ("health", "telemetry", "alive") and rest:
        return (rest.split("/", 1)[0],)
    for prefix, services in RIGHTFUL_PREFIXES.items():
        if suffix.startswith(prefix):
            return services
    return None


def token_key(service: str, zid: str) -> str:
    """The authority token of a session holding ``service``."""
    return f"{keys.alive(service)}/{zid}"


TOKENS_ALL = "alive/*/*"


class Authority:
    """Which session holds which service, from the authority tokens; the verdict on each message.

    ``on_token`` is a liveliness callback (store only); ``check`` runs in subscriber callbacks.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._holders: dict[str, list[str]] = {}  # service -> zids in the order they declared
        self._claimed: set[str] = set()
        self.unauthorised: Counter[str] = Counter()  # by key
        self.conflicts_seen: Counter[str] = Counter()  # by service: second sessions that declared it
        self._pending: dict[str, list[tuple[float, tuple]]] = {}  # src -> (arrival, item): see defer
        self._departed: dict[str, tuple[str, float]] = {}  # zid -> (service, when its token went): GRACE_S more
        self.on_holder: list = []  # callables(zid) run after a session's token arrived (the Bus's release)

    def on_token(self, suffix: str, alive: bool) -> None:
        parts = suffix.split("/")
        if len(parts) != 3 or parts[0] != "alive":
            return
        service, zid = parts[1], parts[2]
        with self._lock:
            holders = self._holders.setdefault(service, [])
            arrived = alive and zid not in holders
            if arrived:
                holders.append(zid)
                self._claimed.add(service)
                if len(holders) > 1:
                    self.conflicts_seen[service] += 1
            elif not alive and zid in holders:
                if holders[0] == zid:  # its last messages may still be on their way (it closed, or died)
                    self._departed[zid] = (service, time.monotonic())
                holders.remove(zid)
        if arrived:
            for release in self.on_holder:
                release(zid)

    def holder(self, service: str) -> str | None:
        """The session heard for ``service``: the earliest declared that is still present."""
        with self._lock:
            holders = self._holders.get(service)
            return holders[0] if holders else None

    def conflicts(self) -> frozenset[str]:
        """Services held by more than one session right now."""
        with self._lock:
            return frozenset(s for s, h in self._holders.items() if len(h) > 1)

    def allowed(self, suffix: str, src: object) -> bool:
        """Whether a message on ``suffix`` from session ``src`` (the header's ``src``) is heard."""
        services = rightful(suffix)
        if services is None:
            return True
        with self._lock:
            if not any(s in self._claimed for s in services):
                return not suffix.startswith("cmd/") or bool(services)
            if any(self._holders.get(s) and self._holders[s][0] == src for s in services):
                return True
            gone = self._departed.get(src) if isinstance(src, str) else None
            return gone is not None and gone[0] in services and time.monotonic() - gone[1] <= GRACE_S

    # -- a newcomer's first messages ------------------------------------------------------------
    # A session's data may overtake its own token declaration (Zenoh sends express data at once and
    # declarations on their own priority), so a message from a session that holds no token at all
    # waits up to GRACE_S for the session's token before it is judged; anything else is judged now.
    def unknown(self, src: object) -> bool:
        """``src`` names a session that holds no token we know of."""
        if not isinstance(src, str) or not src:
            return False
        with self._lock:
            return not any(src in h for h in self._holders.values())

    def defer(self, src: str, item: tuple, now: float) -> bool:
        """Keep ``item`` (suffix, msg, deliver) until ``src``'s token comes; False when full."""
        with self._lock:
            queue = self._pending.get(src)
            if queue is None:
                if len(self._pending) >= MAX_PENDING_SESSIONS:
                    return False
                queue = self._pending[src] = []
            if len(queue) >= MAX_PENDING_PER_SESSION:
                return False
            queue.append((now, item))
            return True

    def take_pending(self, now: float, zid: str | None = None) -> tuple[list[tuple], list[tuple]]:
        """(items of ``zid`` to judge again now that its token came, items past GRACE_S to drop)."""
        with self._lock:
            ready = [item for _, item in self._pending.pop(zid, [])] if zid is not None else []
            expired = []
            for src in list(self._pending):
                queue = self._pending[src]
                expired += [item for t, item in queue if now - t > GRACE_S]
                queue[:] = [(t, item) for t, item in queue if now - t <= GRACE_S]
                if not queue:
                    del self._pending[src]
            return ready, expired

    def count(self, suffix: str) -> None:
        with self._lock:
            self.unauthorised[suffix] += 1

    def snapshot(self) -> dict:
        with self._lock:
            return {"unauthorised": dict(self.unauthorised), "conflicts": dict(self.conflicts_seen),
                    "holders": {s: h[0] for s, h in self._holders.items() if h}}
