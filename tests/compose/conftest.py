"""Fixtures for the compose tests: a real Docker engine, the real images, real containers.

* ``mobman_image`` (session): runs ``deploy/build-images.sh`` once; every step
  skips when up to date, so all compose tests share one build.
* ``docker_client`` (session): the Docker SDK client; fails (never skips) when
  no engine answers: deselect these tests with ``-m "not compose"`` instead.
* ``compose``: a docker-compose project with a unique name, its own router
  port and run folder; ``down -v`` at teardown.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import docker
import pytest

from tests.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]
IMAGE_TAG = os.environ.get("MOBMAN_TAG", "latest")
# pytest-timeout covers fixture set-up: the first compose test may pay a cold
# image build (2.6 min on a quiet host, 9.4 min measured under heavy load).
COLD_BUILD_TIMEOUT_S = 900


def compose_command() -> list[str]:
    """``docker-compose`` (v1) or ``docker compose`` (v2), whichever this machine has."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    probe = subprocess.run(["docker", "compose", "version"], capture_output=True)
    if probe.returncode == 0:
        return ["docker", "compose"]
    raise RuntimeError("neither docker-compose nor `docker compose` is installed")


@pytest.fixture(scope="session")
def docker_client():
    try:
        client = docker.from_env(timeout=120)
        client.ping()
    except docker.errors.DockerException as exc:
        pytest.fail(f"no Docker engine answers ({exc}); run with -m 'not compose' on machines without one")
    yield client
    client.close()


@pytest.fixture(scope="session")
def mobman_image(docker_client) -> str:
    """The mobman image, built once per test session from the working tree."""
    started = time.monotonic()
    result = subprocess.run([str(ROOT / "deploy" / "build-images.sh")], cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        pytest.fail(f"deploy/build-images.sh failed ({result.returncode}):\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    print(f"mobman image ready in {time.monotonic() - started:.1f} s")
    tag = f"mobman:{IMAGE_TAG}"
    docker_client.images.get(tag)  # raises if the build did not produce it
    return tag


class ComposeProject:
    """One `docker-compose -p NAME` project of the root docker-compose.yml."""

    def __init__(self, docker_client, run_dir: Path, env: dict[str, str], extra_files: tuple[Path, ...] = ()):
        self.docker = docker_client
        self.name = "mmtest" + uuid.uuid4().hex[:8]
        self.router_port = free_port()
        self.run_dir = run_dir
        self.env = dict(os.environ)
        self.env.update(
            COMPOSE_PROJECT_NAME=self.name,
            MOBMAN_ROUTER_PORT=str(self.router_port),
            MOBMAN_TAG=IMAGE_TAG,
            MOBMAN_RUN=run_dir.name,
        )
        self.env.update(env)
        files = [ROOT / "docker-compose.yml", *extra_files]
        self.base = [*compose_command(), *[a for f in files for a in ("-f", str(f))], "-p", self.name]

    @property
    def router_endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.router_port}"

    def run(self, *args: str, timeout: float = 600, check: bool = True) -> subprocess.CompletedProcess:
        result = subprocess.run([*self.base, *args], cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=timeout)
        if check and result.returncode != 0:
            raise AssertionError(f"{' '.join(args)} failed ({result.returncode}):\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}")
        return result

    def container(self, service: str):
        found = self.docker.containers.list(
            all=True,
            filters={"label": [f"com.docker.compose.project={self.name}", f"com.docker.compose.service={service}"]},
        )
        if not found:
            raise AssertionError(f"no container for service {service!r} in project {self.name}")
        return found[0]

    def health(self, service: str) -> str | None:
        """Docker's health status of the service's container: starting, healthy, unhealthy."""
        state = self.container(service).attrs["State"]
        return state.get("Health", {}).get("Status")

    def network(self):
        return self.docker.networks.get(f"{self.name}_default")

    def logs(self, tail: int = 60) -> str:
        return self.run("logs", "--no-color", "--tail", str(tail), check=False).stdout

    def down(self) -> None:
        self.run("down", "-v", "--remove-orphans", "-t", "5", check=False, timeout=180)


@pytest.fixture
def compose(docker_client, mobman_image, request):
    """A compose project whose outputs go to ./runs/<unique name> (the mounted host folder)."""
    run_dir = ROOT / "runs" / f"compose-test-{uuid.uuid4().hex[:8]}"
    run_dir.mkdir(parents=True)
    project = ComposeProject(docker_client, run_dir, {})
    yield project
    failed = getattr(request.node, "rep_call", None) is None or request.node.rep_call.failed
    if failed:
        print(project.logs(200))
    project.down()
    if not failed:  # a failed run's outputs stay in ./runs for a look
        shutil.rmtree(run_dir, ignore_errors=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when == "call":
        item.rep_call = report
