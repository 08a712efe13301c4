"""Run a campaign's scenarios as ``mobman run`` subprocesses, J at a time here or on a Dask cluster.

Every case is one headless lockstep ``mobman run`` with its own router port (bind-tested and held
by a lock file for the run, so parallel cases, other campaigns and other users never share one)
and its own robot name. ``run_case`` is the unit of work: a plain function of a picklable
``CaseSpec`` that returns the run's files, so a Dask worker on another machine (with mobman
installed, no shared file system) runs exactly what a local thread runs. The campaign folder:

    DIR/scenarios/NAME.toml     written by ``mobman campaign generate``
    DIR/runs/NAME/              the run's outputs (docs/outputs.md) + case.json, written last
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_PORTS = (7500, 7999)
PORT_ATTEMPTS = 3  # a port taken between our bind test and the router's bind: try another
# Environment a run's outcome depends on; passed on to each case and written into its command.
PASSED_ENV = ("MOBMAN_LOCKSTEP_TIMEOUT", "MOBMAN_COMMAND_TIMEOUT")
LOCK_DIR = Path(tempfile.gettempdir()) / "mobman-campaign-ports"
KEPT_OUTPUT_CHARS = 4000  # of a run's stdout and stderr in case.json


class CampaignError(ValueError):
    """A campaign folder or option that cannot be used (exit code 2)."""


@dataclass(frozen=True)
class CaseSpec:
    """One run to make: the scenario's text travels with it (a remote worker has no DIR)."""

    name: str
    scenario_text: str
    robot: str
    ports: tuple[int, int] = DEFAULT_PORTS
    max_wall: float | None = None
    env: dict[str, str] = field(default_factory=dict)


def list_cases(folder: Path) -> list[Path]:
    scenarios = sorted((folder / "scenarios").glob("*.toml"))
    if not scenarios:
        raise CampaignError(f"{folder}/scenarios holds no scenario (make some with `mobman campaign generate`)")
    return scenarios


def finished(folder: Path, name: str) -> bool:
    """A case is finished when its case.json exists (written after every other output)."""
    return (folder / "runs" / name / "case.json").is_file()


# -- one case, anywhere ----------------------------------------------------------------------------

class PortLock:
    """A free TCP port in a range, held by an flock on LOCK_DIR/PORT.lock until released.

    The lock keeps this machine's other cases (threads, Dask workers, other campaigns) off the
    port; the bind test keeps off everything else that already listens there.
    """

    def __init__(self, ports: tuple[int, int], avoid: Iterable[int] = ()):
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        lo, hi = ports
        candidates = [p for p in range(lo, hi + 1) if p not in set(avoid)]
        random.Random(os.getpid() ^ threading.get_ident() ^ time.monotonic_ns()).shuffle(candidates)
        for port in candidates:
            handle = open(LOCK_DIR / f"{port}.lock", "w")  # noqa: SIM115 -- held until release()
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            if _bindable(port):
                self.port, self._handle = port, handle
                return
            handle.close()
        raise CampaignError(f"no free port in {lo}-{hi} (every one is in use or held by another case)")

    def release(self) -> None:
        self._handle.close()


def _bindable(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _load_prctl():
    try:
        import ctypes

        return ctypes.CDLL("libc.so.6", use_errno=True).prctl
    except OSError:
        return None  # not Linux: no such guard


# Looked up here, in the parent: after a fork in a threaded process the child may only call, not dlopen.
_PRCTL = _load_prctl()


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the process that started it dies (Linux).

    A Dask nanny kills a worker it restarts with SIGKILL, and a killed campaign dies without
    cleaning up; without this their ``mobman run`` would go on as orphans. ``mobman run`` stops its
    own children on SIGTERM.
    """
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


def run_argv(scenario: str, out: str, port: int, robot: str, max_wall: float | None) -> list[str]:
    """The ``mobman run`` arguments of one case."""
    argv = ["run", "--scenario", scenario, "--out", out, "--listen", f"tcp/127.0.0.1:{port}", "--robot", robot, "--quiet"]
    if max_wall is not None:
        argv += ["--max-wall", str(max_wall)]
    return argv


def run_case(spec: CaseSpec, out_dir: str | None = None) -> dict:
    """Run one case with ``mobman run``; return its exit code, port, output and (without out_dir) its files.

    With ``out_dir`` the run writes there (the local path); without, it writes into a temporary
    folder and the files come back as bytes in ``result["files"]`` (a Dask worker's path).
    """
    with tempfile.TemporaryDirectory(prefix="mobman-case-") as tmp:
        scenario = Path(tmp) / f"{spec.name}.toml"
        scenario.write_text(spec.scenario_text)
        out = Path(out_dir) if out_dir else Path(tmp) / "run"
        env = dict(os.environ) | spec.env
        tried: list[int] = []
        t0 = time.monotonic()
        while True:
            lock = PortLock(spec.ports, avoid=tried)
            tried.append(lock.port)
            try:
                argv = [sys.executable, "-m", "shared.cli", *run_argv(str(scenario), str(out), lock.port, spec.robot, spec.max_wall)]
                proc = subprocess.run(argv, env=env, capture_output=True, text=True,
                                      preexec_fn=_die_with_parent)
            finally:
                lock.release()
            port_taken = proc.returncode == 2 and "is in use" in proc.stderr
            if not port_taken or len(tried) >= PORT_ATTEMPTS:
                break
        result = {
            "name": spec.name, "exit_code": proc.returncode, "port": lock.port, "robot": spec.robot,
            "host": socket.gethostname(), "wall_s": round(time.monotonic() - t0, 3),
            "stdout": proc.stdout[-KEPT_OUTPUT_CHARS:], "stderr": proc.stderr[-KEPT_OUTPUT_CHARS:],
        }
        if not out_dir:
            result["files"] = {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
        return result


# -- the campaign ----------------------------------------------------------------------------------

@dataclass
class Progress:
    """done/total, successes so far and the ETA, one line per finished case."""

    total: int
    done: int = 0
    skipped: int = 0
    successes: int = 0
    started: float = field(default_factory=time.monotonic)
    quiet: bool = False

    def finished(self, name: str, success: bool | None, outcome: str) -> None:
        self.done += 1
        self.successes += bool(success)
        ran = self.done - self.skipped
        elapsed = time.monotonic() - self.started
        left = self.total - self.done
        eta = elapsed / ran * left if ran else 0.0
        if not self.quiet:
            print(f"campaign: {self.done}/{self.total} done, {self.successes} succeeded; ETA {_duration(eta)}"
                  f"  [{name}: {outcome}]", flush=True)


def _duration(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


def run_campaign(folder: Path, jobs: int = 1, resume: bool = False, ports: tuple[int, int] = DEFAULT_PORTS,
                 max_wall: float | None = None, dask_address: str | None = None, quiet: bool = False) -> dict:
    """Run every scenario of folder/scenarios; return counts {"total", "ran", "skipped", "successes"}.

    Raises:
        CampaignError: no scenarios; finished cases present without ``resume``; bad jobs or ports.
    """
    if jobs < 1:
        raise CampaignError(f"--jobs must be >= 1, got {jobs}")
    if not (1024 <= ports[0] <= ports[1] <= 65535):
        raise CampaignError(f"--ports must be LO-HI within 1024-65535, got {ports[0]}-{ports[1]}")
    scenarios = list_cases(folder)
    done = [p.stem for p in scenarios if finished(folder, p.stem)]
    if done and not resume:
        raise CampaignError(f"{len(done)} case(s) in {folder}/runs already finished; --resume skips them "
                            f"(or remove {folder}/runs to start again)")
    token = os.urandom(3).hex()
    env = {k: os.environ[k] for k in PASSED_ENV if k in os.environ}
    todo = [CaseSpec(p.stem, p.read_text(), robot=f"campaign-{token}-{i:04d}", ports=ports, max_wall=max_wall, env=env)
            for i, p in enumerate(scenarios) if p.stem not in done]
    progress = Progress(total=len(scenarios), done=len(done), skipped=len(done), quiet=quiet)
    progress.successes = sum(bool(_metrics(folder, n).get("success")) for n in done)
    if not quiet:
        where = f"the Dask cluster at {dask_address}" if dask_address else f"{jobs} at a time"
        print(f"campaign: {len(todo)} to run, {len(done)} already finished; {where}; outputs in {folder}/runs", flush=True)

    def save(spec: CaseSpec, future) -> None:
        try:
            result = future.result()
        except Exception as exc:  # noqa: BLE001 -- one broken case (no free port, a lost worker) must not end the campaign
            progress.finished(spec.name, False, f"not run: {type(exc).__name__}: {exc} (--resume tries it again)")
            return
        outcome = _save(folder, spec, result)
        progress.finished(spec.name, _metrics(folder, spec.name).get("success"), outcome)

    if dask_address:
        _run_on_dask(dask_address, todo, save)
    else:
        _run_here(folder, todo, jobs, save)
    ran = len([s for s in todo if finished(folder, s.name)])
    return {"total": len(scenarios), "ran": ran, "skipped": len(done), "successes": progress.successes}


def _run_here(folder: Path, todo: list[CaseSpec], jobs: int, save: Callable[[CaseSpec, Any], None]) -> None:
    with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="case") as pool:
        pending = {}
        for spec in todo:
            out = folder / "runs" / spec.name
            out.mkdir(parents=True, exist_ok=True)
            pending[pool.submit(run_case, spec, str(out))] = spec
        try:
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    save(pending.pop(fut), fut)
        except KeyboardInterrupt:
            # the runs got the same SIGINT from the terminal and end as "interrupted"; not saved, so --resume reruns them
            for fut in pending:
                fut.cancel()
            raise


def _run_on_dask(address: str, todo: list[CaseSpec], save: Callable[[CaseSpec, Any], None]) -> None:
    from distributed import Client, as_completed

    with Client(address) as client:  # the default client while it lasts: as_completed looks for one
        futures = {client.submit(run_case, spec, None, key=f"mobman-case-{spec.robot}", pure=False): spec for spec in todo}
        for fut in as_completed(futures):
            save(futures[fut], fut)


def _save(folder: Path, spec: CaseSpec, result: dict) -> str:
    """Write a finished case: its files (from a remote worker), then case.json. Returns a one-word outcome."""
    out = folder / "runs" / spec.name
    out.mkdir(parents=True, exist_ok=True)
    for rel, data in result.pop("files", {}).items():
        target = out / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    metrics = _metrics(folder, spec.name)
    if metrics.get("ended_by") == "interrupted":
        return "interrupted (not saved; --resume runs it again)"
    scenario = folder / "scenarios" / f"{spec.name}.toml"
    repro = run_argv(str(scenario), str(folder / "runs" / f"{spec.name}-again"), result["port"], spec.robot, spec.max_wall)
    env = " ".join(f"{k}={shlex.quote(v)}" for k, v in spec.env.items())
    result["command"] = (env + " " if env else "") + "mobman " + shlex.join(repro)
    result["env"] = spec.env
    tmp = out / ".case.json.tmp"
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    tmp.replace(out / "case.json")
    if not metrics:
        return f"no metrics.json (exit code {result['exit_code']})"
    return "SUCCESS" if metrics.get("success") else f"FAILED ({metrics.get('ended_by')})"


def _metrics(folder: Path, name: str) -> dict:
    path = folder / "runs" / name / "metrics.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}

