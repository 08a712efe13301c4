"""The TLS + access-control variant of the stack (deploy/zenoh/tls-acl/docker-compose.tls.yml).

Services in their containers reach the router over mutually authenticated TLS
with their own certificates: their health checks (liveliness over TLS) pass
and a host tool holding the `monitor` certificate sees their health reports,
while a plain-TCP client is refused.
"""

from __future__ import annotations

import subprocess
import threading
import uuid

import pytest
import zenoh

from shared.bus import BusSettings
from tests.compose.conftest import COLD_BUILD_TIMEOUT_S, ROOT, ComposeProject
from tests.compose.test_acl import TLS_DIR, client_config, open_bus
from tests.conftest import wait_until

pytestmark = [pytest.mark.compose, pytest.mark.timeout(COLD_BUILD_TIMEOUT_S)]

SERVICES = ("localization", "arm_control")


def test_services_run_over_tls(docker_client, mobman_image, tmp_path):
    certs = tmp_path / "certs"
    subprocess.run([str(TLS_DIR / "gen-certs.sh"), str(certs)], check=True, capture_output=True)
    run_dir = ROOT / "runs" / f"compose-test-tls-{uuid.uuid4().hex[:8]}"
    run_dir.mkdir(parents=True)
    project = ComposeProject(docker_client, run_dir, {"MOBMAN_TLS_CERTS": str(certs)},
                             extra_files=(TLS_DIR / "docker-compose.tls.yml",))
    try:
        project.run("up", "-d", "router", *SERVICES)
        for service in SERVICES:
            wait_until(lambda: project.health(service) == "healthy", timeout=240, interval=1.0,
                       what=f"{service} healthy over TLS")

        seen: set[str] = set()
        lock = threading.Lock()

        def on_health(sample: zenoh.Sample) -> None:
            with lock:
                seen.add(str(sample.key_expr).rsplit("/", 1)[-1])

        monitor = open_bus(client_config(certs, "monitor", tmp_path, project.router_port), project.router_port, "monitor")
        try:
            monitor.subscribe_raw("mobman/mm1/health/*", on_health)
            wait_until(lambda: set(SERVICES) <= seen, timeout=30, what="health reports of the TLS services")
        finally:
            monitor.close()

        plain = BusSettings(robot="mm1", mode="client", connect=[project.router_endpoint]).zenoh_config()
        plain.insert_json5("connect/timeout_ms", "3000")
        with pytest.raises(zenoh.ZError):
            zenoh.open(plain).close()
    except AssertionError:
        print(project.logs(80))
        raise
    finally:
        project.down()
        subprocess.run(["rm", "-rf", str(run_dir)], check=False)
