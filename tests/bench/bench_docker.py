"""Container figures: cold and warm image builds, `up` to the first tick.

    .venv/bin/python tests/bench/bench_docker.py [--runs N] [--skip-cold] [--skip-up]

* cold build: every stage from nothing, under bench-only tags (the project's
  images are left alone): debootstrap base image, wheelhouse download (pip's
  HTTP cache may be warm: said in the output), dependency image, code image
  with --no-cache.
* warm build: the code image after a code change (a changed file in the
  context), i.e. what a developer waits for; N times.
* up -> first tick: `docker-compose up -d` of the root compose file until the
  simulator's first `clock` message reaches a host client; N times, each
  followed by `down`.

Prints median and p99 of each (with N runs, p99 is the worst of the N).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.compose.conftest import compose_command  # noqa: E402
from tests.compose.watch import StackWatcher  # noqa: E402
from tests.conftest import free_port  # noqa: E402

STAMP = ROOT / "tests" / "compose" / ".bench-stamp"


def timed(argv: list[str], env: dict | None = None) -> float:
    start = time.monotonic()
    result = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    return time.monotonic() - start


def summary(name: str, values: list[float]) -> None:
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, int(round(0.99 * (len(ordered) - 1))))]
    print(f"{name:34s} median {statistics.median(values):7.1f} s   p99 {p99:7.1f} s   (n={len(values)})")


def cold_build() -> None:
    suffix = uuid.uuid4().hex[:6]
    base, deps, image = f"mobman/base:bench-{suffix}", f"mobman/deps:bench-{suffix}", f"mobman:bench-{suffix}"
    env = dict(os.environ, MOBMAN_BASE_IMAGE=base)
    try:
        t_base = timed([str(ROOT / "deploy/build-base-image.sh"), "--force", "--tag", base])
        t_wheels = timed([str(ROOT / "deploy/build-wheelhouse.sh"), "--force"])
        t_deps = timed(["docker", "build", "--quiet", "--no-cache", "--build-arg", f"BASE_IMAGE={base}",
                        "-f", str(ROOT / "deploy/Dockerfile.deps"), "-t", deps, str(ROOT / "deploy/wheelhouse")], env)
        t_code = timed(["docker", "build", "--quiet", "--no-cache", "--build-arg", f"BASE_IMAGE={deps}",
                        "-f", str(ROOT / "deploy/Dockerfile"), "-t", image, str(ROOT)])
    finally:
        subprocess.run(["docker", "rmi", "-f", image, deps, base], capture_output=True)
    print(f"cold build: base (debootstrap) {t_base:.1f} s, wheelhouse (pip download; HTTP cache may be warm) "
          f"{t_wheels:.1f} s, deps image {t_deps:.1f} s, code image {t_code:.1f} s")
    summary("cold build, all stages", [t_base + t_wheels + t_deps + t_code])


def warm_builds(runs: int) -> None:
    tag = f"mobman:{os.environ.get('MOBMAN_TAG', 'latest')}"
    times = []
    try:
        for _ in range(runs):
            STAMP.write_text(uuid.uuid4().hex)  # a code change: the context differs
            times.append(timed(["docker", "build", "--quiet", "--build-arg", "BASE_IMAGE=mobman/deps:latest", "-f", str(ROOT / "deploy/Dockerfile"), "-t", tag, str(ROOT)]))
    finally:
        STAMP.unlink(missing_ok=True)
    timed(["docker", "build", "--quiet", "--build-arg", "BASE_IMAGE=mobman/deps:latest", "-f", str(ROOT / "deploy/Dockerfile"), "-t", tag, str(ROOT)])
    summary("warm build (code change)", times)


def up_to_first_tick(runs: int) -> None:
    times, downs = [], []
    for _ in range(runs):
        project, port = "mmbench" + uuid.uuid4().hex[:6], free_port()
        run_dir = Path(tempfile.mkdtemp(prefix="bench-", dir=ROOT / "runs"))
        env = dict(os.environ, COMPOSE_PROJECT_NAME=project, MOBMAN_ROUTER_PORT=str(port), MOBMAN_RUN=run_dir.name)
        base = [*compose_command(), "-f", str(ROOT / "docker-compose.yml"), "-p", project]
        try:
            start = time.monotonic()
            # `up -d` returns once the router is healthy and every container is created;
            # the simulator's tick 0 waits for all services, so a watcher opened now sees it.
            subprocess.run([*base, "up", "-d"], cwd=ROOT, env=env, check=True, capture_output=True)
            with StackWatcher(f"tcp/127.0.0.1:{port}") as watch:
                while watch.last("clock") is None:
                    if time.monotonic() - start > 300:
                        raise SystemExit("no clock tick within 300 s of `up`")
                    time.sleep(0.05)
                times.append(time.monotonic() - start)
        finally:
            downs.append(timed([*base, "down", "-v", "-t", "5"], env))
            shutil.rmtree(run_dir, ignore_errors=True)
    summary("up -> first tick", times)
    summary("down", downs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--skip-cold", action="store_true")
    parser.add_argument("--skip-up", action="store_true")
    args = parser.parse_args()
    (ROOT / "runs").mkdir(exist_ok=True)
    subprocess.run([str(ROOT / "deploy/build-images.sh")], cwd=ROOT, check=True, capture_output=True)
    print(f"host: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    if not args.skip_cold:
        cold_build()
    warm_builds(args.runs)
    if not args.skip_up:
        up_to_first_tick(args.runs)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
