"""``mobman run``: the whole mission on one machine, every service its own process on loopback.

It starts a router (listening on ``--listen``, printed so that ``mobman
monitor`` or any Zenoh client can join), the controllers, then the simulator;
shows progress; evaluates the run (shared/evaluation.py); and writes its
outputs (docs/outputs.md). The scenario is loaded and validated here, once,
and every process is handed the same explicit path. Exit code: 0 success, 1 a failed task (or a dead service,
a timeout, an interruption), 2 bad input. No process is left behind, even on
Ctrl-C.

``--secure`` runs the whole stack under TLS and access control (shared/secure.py): throw-away
certificates, the router on ``tls/`` only with the generated ACL (shared/acl.py), every child
with its own identity and the run's own session with the read-only ``monitor`` one (``operator``
when ``--params`` must set parameters).
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from shared import keys, processes, secure
from shared.bus import DEFAULT_ENDPOINT, Bus, BusSettings
from shared.evaluation import RunRecorder, run_end
from shared.param_client import ServiceQueryError, load_param_file, set_params
from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]
# What --record keeps: everything but the camera frames (230 kB each, 20 a second).
RECORDED = (keys.CLOCK, keys.ODOM, keys.SCAN, keys.JOINTS, keys.GRIPPER, "state/**", "perception/**",
            "coord/**", "cmd/**", "truth/**", "telemetry/**", "health/**", keys.SRV_PARAM_EVENTS_ALL)
START_TIMEOUT_S = 180.0  # s: importing numpy, SciPy, cvxpy and OpenCV takes minutes on a loaded 2-core host
DEATH_GRACE_S = 5.0  # wall s the run goes on after a service died, so the supervisor's stop is recorded


def _endpoint_port(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--listen must be tcp/HOST:PORT or tls/HOST:PORT, got {endpoint!r}")
    return host.strip("[]"), int(port)


def _loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _port_free(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _wait_port(host: str, port: int, timeout: float, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the router exited with code {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"the router does not listen on {host}:{port} after {timeout} s")


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when ``mobman run`` dies, however it dies (SIGKILL included).

    Linux's PR_SET_PDEATHSIG; elsewhere nothing (the children are then stopped only by a run that
    exits normally). Each child has its own session, so without this a killed run would orphan them.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


class Processes:
    """The run's child processes, each in its own process group, logs under OUT/logs."""

    def __init__(self, log_dir: Path, env: dict):
        self.log_dir = log_dir
        self.env = env
        self.children: dict[str, subprocess.Popen] = {}
        self._logs: list = []

    def start(self, name: str, argv: list[str], env: dict | None = None) -> subprocess.Popen:
        """Start ``argv`` as ``name``; ``env`` (the run's environment by default) for this child only."""
        log = open(self.log_dir / f"{name}.log", "wb")
        self._logs.append(log)
        proc = subprocess.Popen(argv, cwd=ROOT, env=self.env if env is None else env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=die_with_parent)  # noqa: PLW1509 -- one prctl call, no locks taken
        self.children[name] = proc
        # which process is which, for a user (or a test) who wants to signal one
        # written whole then renamed, so a reader never sees a half-written file
        tmp = self.log_dir / "pids.json.tmp"
        tmp.write_text(json.dumps({n: p.pid for n, p in self.children.items()}, indent=1))
        os.replace(tmp, self.log_dir / "pids.json")
        return proc

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.children.items() if p.poll() is not None]

    def stop(self, names: list[str] | None = None, timeout: float = 5.0) -> None:
        names = list(self.children) if names is None else [n for n in names if n in self.children]
        for n in names:
            p = self.children[n]
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for n in names:
            p = self.children[n]
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)

    def close(self) -> None:
        self.stop()
        for log in self._logs:
            log.close()


class Progress:
    """One status line a second: sim time, phase, task, weights."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.last = 0.0

    def show(self, rec, n_tasks: int, force: bool = False) -> None:
        now = time.monotonic()
        if self.quiet or rec.last_truth is None or (not force and now - self.last < 1.0):
            return
        self.last = now
        plan, truth = rec.last_plan or {}, rec.last_truth or {}
        row = rec.rows.get(rec.max_tick - 1, {})  # the newest tick whose weights are in
        task = plan.get("task")
        task_s = f"{task + 1}/{n_tasks} {plan.get('task_name') or ''}" if task is not None else "-"
        stop = " STOPPED(" + plan.get("stop_reason", "") + ")" if plan.get("stop") else ""
        print(
            f"t={truth.get('t', 0.0):7.2f}s  phase={plan.get('phase', '-'):9s} task={task_s:12s} "
            f"w_mobile={row.get('w_mobile', float('nan')):5.2f} w_acq={row.get('w_acquisition', float('nan')):5.2f} "
            f"w_retract={row.get('w_retract', float('nan')):5.2f}{stop}",
            flush=True,
        )


MAX_SEED = 2**32 - 1  # numpy's SeedSequence takes any non-negative int; one 32-bit word is plenty


def check_arguments(args: argparse.Namespace) -> None:
    """The command line's values, before anything starts. Raises ValueError with one line."""
    if args.scenario is not None and not args.scenario.strip():
        raise ValueError("--scenario '': empty; name a scenario file, or leave --scenario out for the default")
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed {args.seed}: expected an integer in [0, {MAX_SEED}]")
    if args.max_wall is not None and not (args.max_wall > 0 and args.max_wall < 1e7):
        raise ValueError(f"--max-wall {args.max_wall}: expected a positive number of seconds")
    if not 1 <= args.view_port <= 65535:
        raise ValueError(f"--view-port {args.view_port}: expected a port in [1, 65535]")
    if args.out is not None and not args.out.strip():
        raise ValueError("--out '': empty; name an output folder")


def resolve_listen(args: argparse.Namespace) -> str:
    """The router's endpoint: ``--listen``, else the default (``tls/`` under ``--secure``). Raises ValueError."""
    if args.secure and args.zenoh_config is not None:
        raise ValueError("--secure makes its own zenoh configuration (TLS, access control); leave out --zenoh-config")
    if args.listen is None:
        return DEFAULT_ENDPOINT.replace("tcp/", "tls/", 1) if args.secure else DEFAULT_ENDPOINT
    if args.secure and not args.listen.startswith("tls/"):
        raise ValueError(f"--listen {args.listen}: --secure listens on TLS only; give a tls/HOST:PORT endpoint")
    return args.listen


def secure_identities(args: argparse.Namespace) -> tuple[str, ...]:
    """Who gets a certificate under ``--secure``: every child as itself, and the run's own session
    (with ``--record`` and ``--view``) as the read-only monitor, or the operator when ``--params``
    has parameters to set."""
    own = secure.acl.OPERATOR if args.params else secure.acl.MONITOR
    return (*processes.CONTROLLERS, processes.SIM, own, *([secure.acl.MONITOR] if own != secure.acl.MONITOR else []))


def make_out(out: Path) -> None:
    """Create the output folder (and its logs/). Raises ValueError with one line."""
    try:
        (out / "logs").mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot create or write there ({exc.strerror or exc})") from exc


def run(args: argparse.Namespace) -> int:
    try:
        check_arguments(args)
        args.listen = resolve_listen(args)
        scenario_path = (Path(args.scenario) if args.scenario else DEFAULT_SCENARIO).resolve()
        scenario = load_scenario(scenario_path)
        host, port = _endpoint_port(args.listen)
        param_changes = load_param_file(args.params, processes.CONTROLLERS) if args.params else []
    except (ScenarioError, ValueError, ServiceQueryError) as exc:
        print(f"mobman run: {exc}", file=sys.stderr)
        return 2
    if args.zenoh_config is not None and not Path(args.zenoh_config).is_file():
        print(f"mobman run: --zenoh-config {args.zenoh_config}: no such file", file=sys.stderr)
        return 2
    if not _loopback(host) and not args.secure:
        print(f"mobman run: warning: --listen {args.listen} opens the robot to that network: anyone who reaches it "
              "may publish; use --secure (TLS + access control), or --zenoh-config with deploy/zenoh/tls-acl", file=sys.stderr)
    if not _port_free(host, port):
        print(f"mobman run: {args.listen} is in use (another run?); pick another with --listen", file=sys.stderr)
        return 2
    seed = scenario.seed if args.seed is None else args.seed
    out = Path(args.out) if args.out else ROOT / "runs" / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        make_out(out)
    except ValueError as exc:
        print(f"mobman run: {exc}", file=sys.stderr)
        return 2
    robot = args.robot or os.environ.get("MOBMAN_ROBOT", "mm1")
    mode = "realtime" if args.realtime else "lockstep"
    env = dict(os.environ)
    env.update(
        PYTHONUNBUFFERED="1", MOBMAN_ROBOT=robot, ZENOH_MODE="client", ZENOH_CONNECT=args.listen,
        MOBMAN_TIME_MODE=mode, MOBMAN_SEED=str(seed), MOBMAN_RATE=str(scenario.rate),
    )
    for k in ("ZENOH_LISTEN", "ZENOH_CONFIG", "MOBMAN_SCENARIO"):
        env.pop(k, None)
    config = [] if args.zenoh_config is None else ["--zenoh-config", str(Path(args.zenoh_config).resolve())]
    if config:  # the bottom layer of every child's session (TLS, access control); env and options on top
        env["ZENOH_CONFIG"] = config[1]

    tls = None
    if args.secure:  # the bottom layer of every session is its own identity's config
        tls = secure.make(secure_identities(args), extra_names=(host,))
        env["ZENOH_CONFIG"] = str(tls.config(secure.acl.MONITOR))
        config = ["--zenoh-config", str(tls.config(secure.ROUTER))]
    own_config = None if tls is None else str(tls.config(secure.acl.OPERATOR if args.params else secure.acl.MONITOR))

    def child_env(identity: str) -> dict | None:
        return None if tls is None else {**env, "ZENOH_CONFIG": str(tls.config(identity))}

    procs = Processes(out / "logs", env)
    interrupted = threading.Event()

    def on_signal(signum, _frame):
        interrupted.set()

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    recorder = RunRecorder(scenario, seed=seed)
    viewer = None  # --view: the Foxglove viewer, outside `procs` so that its death never ends the mission
    ended_by = "interrupted"
    wall0 = time.monotonic()
    try:
        router = procs.start("router", [sys.executable, "-m", "shared.commands.router", "--listen", args.listen, "--robot", robot,
                                        *config])
        _wait_port(host if host not in ("0.0.0.0", "") else "127.0.0.1", port, START_TIMEOUT_S, router)
        print(f"mobman run: scenario {scenario.name} (seed {seed}, {mode}); router on {args.listen}; outputs in {out}", flush=True)
        if tls is not None:
            join = tls.export(out / "secure", secure.acl.MONITOR)
            print(f"mobman run: secure: TLS only, access control, throw-away certificates (one per service); "
                  f"join read-only with --zenoh-config {join} --connect {args.listen}", flush=True)
        if args.view:
            viewer = _start_viewer(args, robot, env, out / "logs")
        run_bus = BusSettings(robot=robot, mode="client", connect=[args.listen],
                              config_file=own_config or (config[1] if config else None))
        with Bus(run_bus, name="run") as bus:
            alive: set[str] = set()
            bus.watch_liveliness(keys.ALIVE_ALL, lambda s, up: (alive.add if up else alive.discard)(s.split("/", 1)[1]))
            recorder.own_authority = bus.authority
            for key in RunRecorder.KEYS:
                bus.subscribe(key, recorder.on_message)
            if args.record:
                recorded = [f"mobman/{robot}/{k}" for k in RECORDED]
                procs.start("record", [sys.executable, "-m", "shared.cli", "record", "-o", args.record, "--quiet",
                                       "--connect", args.listen, "--robot", robot, *recorded], child_env(secure.acl.MONITOR))
            scenario_arg = ["--scenario", str(scenario_path)]
            for name in processes.CONTROLLERS:
                reads = scenario_arg if name in processes.SCENARIO_READERS else []
                procs.start(name, [sys.executable, "-m", processes.module_for(name), *reads], child_env(name))
            ended_by = _wait_for(lambda: all(n in alive for n in processes.CONTROLLERS), procs, interrupted,
                                 START_TIMEOUT_S, "controllers")
            if ended_by == "ok" and param_changes:
                ended_by = _send_param_changes(bus, args.params, param_changes)
            if ended_by == "ok":
                sim_args = [sys.executable, "-m", processes.module_for(processes.SIM), *scenario_arg, "--seed", str(seed)]
                procs.start(processes.SIM, sim_args, child_env(processes.SIM))
                ended_by = _mission_loop(args, scenario, recorder, procs, interrupted, wall0)
            procs.stop(["sim"])
            time.sleep(0.3)  # let the last messages arrive
            if args.record:
                procs.stop(["record"], timeout=10.0)
    except RuntimeError as exc:
        print(f"mobman run: {exc}", file=sys.stderr)
        ended_by = "startup_failed"
    finally:
        if viewer is not None:
            _stop_viewer(viewer)
        procs.close()
        if tls is not None:
            tls.remove()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    wall = time.monotonic() - wall0
    metrics = recorder.write(out, wall, ended_by)
    _summary(metrics, out)
    if ended_by == "bad_params":
        return 2
    return 0 if metrics["success"] else 1


def _send_param_changes(bus, path: str, changes) -> str:
    """``--params``: every change of the file through the services' ``srv/<service>/params``, before the
    simulator's first tick, so a named tick is one the service has not stepped yet. "ok" or "bad_params"."""
    for change in changes:
        try:
            set_params(bus, change.service, change.values, change.tick, who=f"mobman run --params {path}")
        except ServiceQueryError as exc:
            print(f"mobman run: --params {path}: {exc}", file=sys.stderr)
            return "bad_params"
    print(f"mobman run: --params {path}: {len(changes)} change(s) accepted", flush=True)
    return "ok"


def _start_viewer(args, robot: str, env: dict, log_dir: Path) -> subprocess.Popen:
    """``mobman view`` as a child (its log in logs/viewer.log); it only listens, so a failing viewer is reported, not fatal."""
    log = open(log_dir / "viewer.log", "wb")  # noqa: SIM115 -- handed to the child, closed below
    proc = subprocess.Popen([sys.executable, "-m", "shared.cli", "view", "--connect", args.listen, "--robot", robot,
                             "--port", str(args.view_port)], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=die_with_parent)  # noqa: PLW1509
    log.close()  # the child holds its own descriptor
    print(f"mobman run: Foxglove view on ws://127.0.0.1:{args.view_port} (log: {log_dir / 'viewer.log'})", flush=True)
    return proc


def _stop_viewer(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        print(f"mobman run: the viewer had exited with code {proc.returncode}; see logs/viewer.log", file=sys.stderr)
        return
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


def _wait_for(predicate, procs: Processes, interrupted, timeout: float, what: str) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if interrupted.is_set():
            return "interrupted"
        if predicate():
            return "ok"
        dead = procs.dead()
        if dead:
            name, code = dead[0]
            print(f"mobman run: {name} exited with code {code} during start-up; see its log", file=sys.stderr)
            return f"service_died:{name}"
        time.sleep(0.05)
    print(f"mobman run: {what} not alive after {timeout} s", file=sys.stderr)
    return "startup_timeout"


def _mission_loop(args, scenario, recorder, procs: Processes, interrupted, wall0: float) -> str:
    progress = Progress(args.quiet)
    max_wall = args.max_wall if args.max_wall else max(600.0, 10.0 * scenario.max_time)
    while True:
        if interrupted.is_set():
            return "interrupted"
        dead = procs.dead()
        if dead:
            name, code = dead[0]
            print(f"mobman run: {name} died (exit code {code}); the supervisor stops the robot; ending the run", file=sys.stderr)
            deadline = time.monotonic() + DEATH_GRACE_S
            while time.monotonic() < deadline and not interrupted.is_set():
                progress.show(recorder, len(scenario.tasks))
                time.sleep(0.05)
            return f"service_died:{name}"
        progress.show(recorder, len(scenario.tasks))
        end = run_end(recorder)
        if end == "done":
            progress.show(recorder, len(scenario.tasks), force=True)
            return end
        if end == "max_time":
            print(f"mobman run: max_time {scenario.max_time} s reached", file=sys.stderr)
            return end
        if time.monotonic() - wall0 > max_wall:
            print(f"mobman run: wall-clock limit {max_wall} s reached", file=sys.stderr)
            return "wall_timeout"
        time.sleep(0.05)


def _summary(metrics: dict, out: Path) -> None:
    tasks = ", ".join(
        f"{t['pick']}: {'placed' if t['placed'] else ('picked' if t['picked'] else 'not picked')}"
        + (f" ({t['place_error_m'] * 100:.1f} cm)" if t.get("place_error_m") is not None else "")
        for t in metrics["tasks"]
    )
    loc = metrics["localization"]
    print(
        f"mobman run: {'SUCCESS' if metrics['success'] else 'FAILED'} ({metrics['ended_by']}) — {tasks}; "
        f"sim {metrics['sim_time_s']:.1f} s in {metrics['wall_time_s']:.1f} s wall; collisions {metrics['collisions']}; "
        f"localization rms {loc['rms_position_error_m']} m\nmobman run: outputs in {out}",
        flush=True,
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help="scenario file (default: the bundled reproduction of the paper's experiment)")
    p.add_argument("--out", help="output folder (default runs/<scenario>-<time>)")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--realtime", action="store_true", help="run on the wall clock instead of lockstep")
    p.add_argument("--listen", help=f"router endpoint (default {DEFAULT_ENDPOINT}; with --secure tls/127.0.0.1:7447)")
    p.add_argument("--robot", help="robot name (default mm1, env MOBMAN_ROBOT)")
    p.add_argument("--zenoh-config", help="zenoh json5 config of the router and every session (TLS, access control); "
                                          "--listen still names the endpoint (tcp/ or tls/)")
    p.add_argument("--secure", action="store_true",
                   help="TLS + access control: throw-away certificates, one identity per service; a plain tcp/ client "
                        "cannot connect (docs/architecture.md, 'Who may publish what')")
    p.add_argument("--max-wall", type=float, help="give up after this many wall seconds")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--view", action="store_true", help="also serve a live Foxglove view (mobman view) on 127.0.0.1:--view-port")
    p.add_argument("--view-port", type=int, default=8765, help="port of the --view Foxglove WebSocket server (default 8765)")
    p.add_argument("--params", metavar="FILE.toml",
                   help="run-time parameters: [SERVICE] tables from the start, [[at]] tick/service/set at a tick "
                        "(what mobman param dump writes; docs/parameters.md)")
    p.add_argument("--record", metavar="FILE.mcap", help="also record the run's key space (all but camera frames) into MCAP")


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="run the mission: router, simulator and every service on loopback")
    add_arguments(p)
    p.set_defaults(func=run)
