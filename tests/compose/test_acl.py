"""Test 4: under the TLS + access-control example, each controller publishes only its own cmd/ key.

The router runs in the mobman image with deploy/zenoh/tls-acl/router.json5
exactly as shipped; certificates are generated for this test by
deploy/zenoh/tls-acl/gen-certs.sh. Clients are real Zenoh sessions on the host
using deploy/zenoh/tls-acl/client.json5 (certificate paths pointed at the test's
copies). An observer (CN "sim") records what the router delivers. The last test runs the
whole ACL matrix of tests/foundation/test_acl_matrix.py against this container's router.
"""

from __future__ import annotations

import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from shared.bus import Bus, BusSettings
from tests.compose.conftest import COLD_BUILD_TIMEOUT_S, ROOT
from tests.conftest import free_port, wait_until
from tests.foundation.test_acl_matrix import check_acl_matrix

pytestmark = [pytest.mark.compose, pytest.mark.timeout(COLD_BUILD_TIMEOUT_S)]

TLS_DIR = ROOT / "deploy" / "zenoh" / "tls-acl"
ROBOT = "mm1"
QD = [0.0] * 7


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    subprocess.run([str(TLS_DIR / "gen-certs.sh"), str(out)], check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def acl_router(docker_client, mobman_image, certs):
    """The example router in a container, TLS port published on 127.0.0.1 only."""
    port = free_port()
    container = docker_client.containers.run(
        mobman_image,
        ["mobman", "router", "--zenoh-config", "/app/deploy/zenoh/tls-acl/router.json5", "--listen", "tls/0.0.0.0:7447"],
        environment={"MOBMAN_ROBOT": ROBOT},
        volumes={str(certs): {"bind": "/tls", "mode": "ro"}},
        ports={"7447/tcp": ("127.0.0.1", port)},
        detach=True,
        remove=False,
    )
    try:
        wait_until(lambda: b"listening on" in container.logs(), timeout=60, what="the TLS router to listen")
        yield port
    finally:
        container.remove(force=True)


def client_config(certs: Path, identity: str | None, tmp: Path, port: int) -> Path:
    """The shipped client.json5 with this test's certificate paths and a finite connect timeout."""
    text = (TLS_DIR / "client.json5").read_text()
    for shipped in ('timeout_ms: { client: -1 }', 'exit_on_failure: { client: false }', '"/tls/self/', '"/tls/ca.pem"'):
        assert shipped in text, f"client.json5 changed: {shipped!r} not found"
    text = text.replace("timeout_ms: { client: -1 }", "timeout_ms: { client: 3000 }")
    text = text.replace("exit_on_failure: { client: false }", "exit_on_failure: { client: true }")
    text = text.replace('"/tls/ca.pem"', f'"{certs}/ca.pem"')
    if identity is None:  # no client certificate at all
        text = "\n".join(line for line in text.splitlines() if "/tls/self/" not in line)
    else:
        text = text.replace('"/tls/self/', f'"{certs}/{identity}/')
    path = tmp / f"client-{identity}.json5"
    path.write_text(text)
    return path


def open_bus(config: Path, port: int, name: str) -> Bus:
    settings = BusSettings(robot=ROBOT, mode="client", connect=[f"tls/localhost:{port}"], config_file=str(config))
    return Bus(settings, name=name).open()


class Observer:
    """Keys and producer names (the bus attachment) of every sample the router delivers."""

    def __init__(self):
        self.seen: list[tuple[str, str]] = []
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        producer = sample.attachment.to_bytes().decode() if sample.attachment is not None else "?"
        with self._lock:
            self.seen.append((str(sample.key_expr), producer))

    def has(self, key: str, producer: str) -> bool:
        with self._lock:
            return (f"mobman/{ROBOT}/{key}", producer) in self.seen


@pytest.fixture
def observer(acl_router, certs, tmp_path):
    obs = Observer()
    bus = open_bus(client_config(certs, "sim", tmp_path, acl_router), acl_router, "observer")
    try:
        bus.subscribe_raw(f"mobman/{ROBOT}/**", obs)
        time.sleep(0.3)  # subscription reaches the router
        yield obs
    finally:
        bus.close()


def publish_then_mark(bus: Bus, name: str, observer: Observer) -> None:
    """Publish commands, then a telemetry marker; once the marker is delivered the commands had their chance."""
    for _ in range(5):
        bus.publish("cmd/arm", {"qd": QD})
        bus.publish("cmd/wheels", {"u_left": 0.0, "u_right": 0.0})
    bus.publish(f"telemetry/{name}/marker", {"n": 1.0}, check=False)
    wait_until(lambda: observer.has(f"telemetry/{name}/marker", name), timeout=10, what=f"{name}'s telemetry marker")
    time.sleep(0.3)


def test_controller_may_publish_its_own_commands_only(acl_router, certs, observer, tmp_path):
    bus = open_bus(client_config(certs, "arm_control", tmp_path, acl_router), acl_router, "arm_control")
    try:
        publish_then_mark(bus, "arm_control", observer)
        wait_until(lambda: observer.has("cmd/arm", "arm_control"), timeout=5, what="arm_control's cmd/arm")
        assert not observer.has("cmd/wheels", "arm_control")  # platform_control's key (shared/authority.py)
    finally:
        bus.close()


def test_other_service_cannot_publish_commands(acl_router, certs, observer, tmp_path):
    bus = open_bus(client_config(certs, "perception", tmp_path, acl_router), acl_router, "perception")
    try:
        publish_then_mark(bus, "perception", observer)  # its telemetry goes through ...
        bus.publish("perception/marker", {"visible": False, "u": 0.0, "v": 0.0, "area": 0.0, "twist": [0.0, 0.0, 0.0]})
        wait_until(lambda: observer.has("perception/marker", "perception"), timeout=5, what="perception/marker")
    finally:
        bus.close()
    assert not observer.has("cmd/arm", "perception")  # ... its commands do not
    assert not observer.has("cmd/wheels", "perception")


@pytest.mark.parametrize("identity", [None, "intruder"], ids=["no-certificate", "certificate-of-another-ca"])
def test_client_without_robot_credentials_cannot_connect(acl_router, certs, observer, tmp_path, identity):
    config = client_config(certs, identity, tmp_path, acl_router)
    with pytest.raises(zenoh.ZError):
        open_bus(config, acl_router, "intruder").close()
    assert not observer.has("cmd/arm", "intruder")


def test_plain_tcp_client_cannot_connect(acl_router):
    with pytest.raises(zenoh.ZError):
        settings = BusSettings(robot=ROBOT, mode="client", connect=[f"tcp/127.0.0.1:{acl_router}"])
        conf = settings.zenoh_config()
        conf.insert_json5("connect/timeout_ms", "3000")
        zenoh.open(conf).close()


def test_the_whole_acl_matrix_holds_against_the_router_container(acl_router, certs, tmp_path):
    # The same identities x keys matrix (publish, subscribe, tokens, queryables and get) as
    # tests/foundation/test_acl_matrix.py runs against a host router, here against the container's.
    check_acl_matrix(acl_router, certs, tmp_path)
