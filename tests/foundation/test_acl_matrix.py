"""The ACL matrix without Docker: the shipped TLS + access-control router (deploy/zenoh/tls-acl) on
loopback, every identity's real TLS session publishing on every key, subscribing to every key,
declaring every service's liveliness token, answering every service's queryables and querying
them; the router delivers exactly what shared/acl.py (from the authority table) allows, the table
of docs/docker.md: everyone observes (subscribes) and queries ``srv/*/state``; each service
publishes, announces and answers only as itself; only ``operator`` queries ``srv/*/params``."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from shared import acl, keys
from shared.authority import token_key
from shared.bus import Bus, BusSettings
from tests.conftest import ROOT, Process, free_port, wait_port, wait_until

pytestmark = pytest.mark.integration
TLS_DIR = ROOT / "deploy" / "zenoh" / "tls-acl"
ROBOT = "mm1"


def _patched(name: str, certs: Path, tmp: Path, identity: str | None = None) -> Path:
    text = (TLS_DIR / name).read_text().replace('"/tls/ca.pem"', f'"{certs}/ca.pem"')
    text = text.replace('"/tls/router/', f'"{certs}/router/').replace('"/tls/self/', f'"{certs}/{identity}/')
    path = tmp / f"{identity or 'router'}-{name}"
    path.write_text(text)
    return path


def test_the_shipped_router_config_is_the_generated_acl():
    conf = zenoh.Config.from_file(str(TLS_DIR / "router.json5"))
    shipped = json.loads(conf.get_json("access_control"))

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        return [clean(x) for x in v] if isinstance(v, list) else v
    assert clean(shipped) == acl.acl_config()


def _tries(identity: str) -> list[str]:
    """Keys every identity tries: every schema key, its own and another's health, telemetry and params."""
    other = "sim" if identity != "sim" else "localization"
    return sorted({*keys.PUBLISHER, keys.health(identity), keys.health(other), f"telemetry/{identity}/x",
                   f"telemetry/{other}/x", "srv/sim/params", f"srv/{identity}/params/events"})


def _allowed(identity: str, key: str) -> bool:
    from shared.transport import key_matches
    own = acl.published_by(identity) if identity in acl.SERVICES else []
    if identity == acl.OPERATOR and key_matches("srv/*/params", key):
        return True
    return any(key_matches(expr, key) for expr in own)


def test_every_identity_publishes_and_announces_exactly_what_the_table_allows(tmp_path):
    certs = tmp_path / "certs"
    subprocess.run([str(TLS_DIR / "gen-certs.sh"), str(certs)], check=True, capture_output=True)
    port = free_port()
    router = Process([sys.executable, "-m", "shared.commands.router", "--zenoh-config",
                      str(_patched("router.json5", certs, tmp_path)), "--listen", f"tls/127.0.0.1:{port}", "--robot", ROBOT],
                     {"PATH": "/usr/bin:/bin", "PYTHONUNBUFFERED": "1"}, tmp_path / "router.log")
    try:
        wait_port(port, timeout=60)
        check_acl_matrix(port, certs, tmp_path)
    finally:
        router.stop()


def check_acl_matrix(port: int, certs: Path, tmp_path: Path) -> None:
    """The whole matrix against the TLS + ACL router on 127.0.0.1:port (this host's, or a container's:
    tests/compose/test_acl.py), every identity's certificate from ``certs`` (gen-certs.sh)."""
    buses: dict[str, Bus] = {}
    seen: set[tuple[str, str]] = set()
    heard_by: dict[str, set[tuple[str, str]]] = {i: set() for i in acl.IDENTITIES}  # what each identity's subscriber got
    tokens: set[tuple[str, str]] = set()
    lock = threading.Lock()
    observer = None
    try:
        def open_bus(identity: str) -> Bus:
            settings = BusSettings(robot=ROBOT, mode="client", connect=[f"tls/localhost:{port}"],
                                   config_file=str(_patched("client.json5", certs, tmp_path, identity)))
            return Bus(settings, name=identity).open()

        observer = open_bus(acl.MONITOR)
        prefix = f"mobman/{ROBOT}/"

        def on_sample(s):
            with lock:
                seen.add((str(s.key_expr)[len(prefix):], s.attachment.to_bytes().decode()))

        observer.subscribe_raw(prefix + "**", on_sample)
        observer.watch_liveliness("alive/*/*", lambda suffix, up: up and tokens.add(tuple(suffix.split("/")[1:])))
        time.sleep(0.5)
        for identity in acl.IDENTITIES:
            buses[identity] = open_bus(identity)

            def on_own(s, who=identity):
                with lock:
                    heard_by[who].add((str(s.key_expr)[len(prefix):], s.attachment.to_bytes().decode()))
            buses[identity].subscribe_raw(prefix + "**", on_own)
            for service in (*acl.SERVICES[:3], identity, acl.EVALUATE):  # its own token, three others' and the evaluator's
                try:
                    buses[identity].declare_token(token_key(service, buses[identity].zid))
                except zenoh.ZError:
                    pass
        expected = {(k, i) for i in acl.IDENTITIES for k in _tries(i) if _allowed(i, k)}

        def publish_all():
            for identity, bus in buses.items():
                for key in _tries(identity):
                    bus.publish(key, {"probe": 1.0}, check=False)
            with lock:
                return expected <= seen
        try:
            wait_until(publish_all, timeout=60, interval=0.2, what="every allowed publication delivered")
        except AssertionError:
            with lock:
                raise AssertionError(f"never delivered: {sorted(expected - seen)}") from None
        time.sleep(1.0)  # what is refused has had as long as what is allowed
        publish_all()
        time.sleep(0.5)
        with lock:
            delivered, announced = set(seen), set(tokens)
        refused = {(k, i) for i in acl.IDENTITIES for k in _tries(i)} - expected
        assert not (delivered & refused), sorted(delivered & refused)
        zid_of = {bus.zid: identity for identity, bus in buses.items()}
        tools = {acl.MONITOR, acl.OPERATOR}  # the read-only identities may also announce the evaluator (mobman evaluate)
        wrong = [(svc, zid_of[z]) for svc, z in announced if z in zid_of and zid_of[z] != svc
                 and not (svc == acl.EVALUATE and zid_of[z] in tools)]
        assert {zid_of[z] for svc, z in announced if svc == acl.EVALUATE and z in zid_of} == tools
        assert not wrong, wrong
        assert all((i, buses[i].zid) in announced for i in acl.SERVICES)
        # subscribe: every identity is allowed to, and hears exactly the allowed publications of the others
        # (its own publications reach its own subscriber inside its session, without the router)
        with lock:
            heard = {i: {(k, p) for k, p in h if p != i} for i, h in heard_by.items()}
        for identity in acl.IDENTITIES:
            others = {(k, p) for k, p in expected if p != identity}
            assert others <= heard[identity], (identity, sorted(others - heard[identity])[:5])
            assert not (heard[identity] & refused), (identity, sorted(heard[identity] & refused)[:5])
        print(f"ACL matrix: {len(acl.IDENTITIES)} identities x {len(_tries('sim'))} keys: "
              f"{len(expected)} publications allowed and delivered to all {len(acl.IDENTITIES)} subscribers, "
              f"{len(refused)} refused; no identity's token for another service delivered")
        _query_matrix(buses, prefix)
    finally:
        for bus in buses.values():
            bus.close()
        if observer is not None:
            observer.close()


def _query_matrix(buses: dict[str, Bus], prefix: str) -> None:
    """Every identity declares the queryables ``srv/<svc>/state`` and ``srv/<svc>/params`` of every service
    and queries ``srv/*/state`` and ``srv/*/params``: only a service's own queryables answer (declare and
    reply are its own), everyone's state query is answered, only the operator's params query arrives."""
    asked: set[tuple[str, str, str]] = set()  # (owner of the queryable, its key, who asked)
    lock = threading.Lock()
    queryables = []
    for owner, bus in buses.items():
        for service in acl.SERVICES:
            for kind in ("state", "params"):
                key = f"{prefix}srv/{service}/{kind}"

                def answer(query, owner=owner, key=key):
                    with lock:
                        asked.add((owner, key[len(prefix):], query.attachment.to_bytes().decode() if query.attachment else ""))
                    query.reply(key, owner.encode())
                queryables.append(bus.session.declare_queryable(key, answer))

    def expected(querier: str, kind: str) -> set[tuple[str, str]]:
        if kind == "params" and querier != acl.OPERATOR:
            return set()
        return {(f"srv/{s}/{kind}", s) for s in acl.SERVICES if s != querier}

    def ask() -> dict[tuple[str, str], set[tuple[str, str]]]:
        pending = [(q, kind, bus.session.get(f"{prefix}srv/*/{kind}", consolidation=zenoh.ConsolidationMode.NONE,
                                              timeout=2.0, attachment=q.encode()))
                   for q, bus in buses.items() for kind in ("state", "params")]
        got: dict[tuple[str, str], set[tuple[str, str]]] = {}
        for q, kind, replies in pending:
            answers = got.setdefault((q, kind), set())
            for reply in replies:
                if reply.ok is not None and reply.ok.payload.to_bytes().decode() != q:  # its own answer its own, locally
                    answers.add((str(reply.ok.key_expr)[len(prefix):], reply.ok.payload.to_bytes().decode()))
        return got

    def complete():
        got = ask()
        return got if all(expected(q, k) <= got[(q, k)] for q, k in got) else None
    try:
        got = wait_until(complete, timeout=30, interval=0.2, what="every allowed query answered")
    except AssertionError:
        got = ask()
        raise AssertionError({k: sorted(expected(*k) - v) for k, v in got.items() if expected(*k) - v}) from None
    wrong = {k: sorted(v - expected(*k)) for k, v in got.items() if v - expected(*k)}
    assert not wrong, wrong
    with lock:
        foreign = {(o, k, q) for o, k, q in asked if q != o}
    params_askers = {q for _, k, q in foreign if k.endswith("/params")}
    assert params_askers == {acl.OPERATOR}, params_askers  # the others' params queries never left the router
    state_askers = {q for _, k, q in foreign if k.endswith("/state")}
    assert state_askers == set(acl.IDENTITIES), state_askers
    for q in queryables:
        q.undeclare()
    n_state = sum(len(expected(q, "state")) for q in buses)
    print(f"ACL query matrix: {len(buses)} identities x {len(acl.SERVICES)} services' srv/<svc>/state and /params "
          f"queryables: {n_state} state answers, {len(expected(acl.OPERATOR, 'params'))} params answers (operator only) "
          f"delivered; {len(buses) * len(acl.SERVICES) * 2 - 2 * len(acl.SERVICES)} impostor queryables never answered")
