"""Fixtures for tests over real Zenoh sessions on loopback.

* ``router``: a running ``mobman router`` on a free loopback port.
* ``robot_name``: a unique robot name, so parallel tests never share keys.
* ``bus``: a test-side Bus (client of the router) for that robot.
* ``launch(module, *args, env=None)``: start ``python -m module`` connected to
  the router; every launched process is stopped at teardown.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from shared.bus import Bus, BusSettings

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def wait_until(predicate, timeout: float = 10.0, interval: float = 0.02, what: str = "condition"):
    """Poll ``predicate`` until it returns a truthy value; fail the test after ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def process_state(pid: int) -> str | None:
    """The kernel's state letter of ``pid`` (R, S, D, T, Z, ...), or None when there is no such process."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return stat.rsplit(")", 1)[1].split()[0]  # the name in parentheses may hold spaces


def process_gone(pid: int) -> bool:
    """``pid`` has exited. A zombie has: it waits only for its new parent (init, or a subreaper
    such as a CI harness that may never reap it) to collect its status."""
    return process_state(pid) in (None, "Z", "X")


class Process:
    """A launched service process; its output goes to a log file under the test's tmp dir."""

    def __init__(self, argv: list[str], env: dict, log_path: Path):
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self, timeout: float = 5.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")


class Router:
    def __init__(self, tmp_path: Path):
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        # a test router stands alone: inside a container the environment points at the compose router
        env = {k: v for k, v in os.environ.items() if not k.startswith("ZENOH_")}
        env["PYTHONUNBUFFERED"] = "1"
        self.process = Process(
            [sys.executable, "-m", "shared.commands.router", "--listen", self.endpoint],
            env,
            tmp_path / f"router-{self.port}.log",
        )
        wait_port(self.port)

    def stop(self):
        return self.process.stop()


@pytest.fixture
def router(tmp_path):
    r = Router(tmp_path)
    yield r
    r.stop()


@pytest.fixture
def robot_name():
    return "t" + uuid.uuid4().hex[:10]


def client_env(router: Router, robot: str, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env.update(
        PYTHONUNBUFFERED="1",
        MOBMAN_ROBOT=robot,
        ZENOH_MODE="client",
        ZENOH_CONNECT=router.endpoint,
    )
    env.pop("ZENOH_LISTEN", None)
    env.pop("ZENOH_CONFIG", None)
    if extra:
        env.update(extra)
    return env


@pytest.fixture
def bus(router, robot_name):
    with Bus(BusSettings(robot=robot_name, mode="client", connect=[router.endpoint]), name="test") as b:
        yield b


@pytest.fixture
def launch(router, robot_name, tmp_path):
    started: list[Process] = []
    counter = iter(range(1000))

    def _launch(module: str, *args: str, env: dict | None = None) -> Process:
        name = module.replace(".", "_")
        p = Process([sys.executable, "-m", module, *args], client_env(router, robot_name, env), tmp_path / f"{name}-{next(counter)}.log")
        started.append(p)
        return p

    yield _launch
    for p in reversed(started):
        p.stop()


class Collector:
    """Collects decoded messages from a Bus subscription, thread-safely."""

    def __init__(self):
        self.items: list[tuple[str, dict]] = []
        self._lock = threading.Lock()

    def __call__(self, key: str, msg: dict) -> None:
        with self._lock:
            self.items.append((key, msg))

    def messages(self, key: str | None = None) -> list[dict]:
        with self._lock:
            return [m for k, m in self.items if key is None or k == key]

    def last(self, key: str | None = None) -> dict | None:
        msgs = self.messages(key)
        return msgs[-1] if msgs else None


@pytest.fixture
def collector():
    return Collector()
