"""Benchmark and accuracy figures of the localization (paper §III-E), pure (no network).

Run: .venv/bin/python tests/bench/bench_localization.py [--scenario FILE] [--beams 181|361]
 or: ... bench_localization.py --live tcp/127.0.0.1:7447 [--robot mm1]   (beside a running `mobman run`)

Drives the simulator's own world model (sim.world: wheel slip, odometry noise, balance
drift, movers; sim.sensors: ray-cast scans with noise and cm quantisation) along a
pick-and-place route of the scenario at its rate, and runs localize_step on every tick.
Prints, for the EKF and for odometry alone (the same prediction without line updates):
RMS and max position error and RMS heading error, and the EKF's mean NEES after the first
second (3 for a consistent filter with 3 states); then the update time per scan
(p50/p99) and the ray caster's time per scan.

With --live it joins a running mission instead and compares, tick by tick, truth/state with
state/pose (the EKF) and telemetry/localization/odometry (dead reckoning on the same odometry)
until the simulator's clock stops for 5 s.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from services.localization.lines import map_lines_from_segments
from services.localization.step import LocalizerParams, OdomReading, ScanReading, initial_state, localize_step
from shared.geometry import wrap_angle
from shared.robot import WHEEL_DIAMETER, WHEELBASE
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import sensors
from sim.laser import cast_scan
from sim.world import Commands, World

# Paper §V-B: start → in front of the table (bottle) → around the table → beside the box.
PAPER_ROUTE = np.array([[3.0, 3.0], [3.0, 1.6], [6.3, 1.5]])
V_MAX = 0.6  # m/s, cruise speed of the route follower


def wheel_command(v: float, omega: float) -> tuple[float, float]:
    """Eq. 9–12: (u_left, u_right) wheel revolutions per second."""
    delta = omega * WHEELBASE / (WHEEL_DIAMETER * math.pi)
    base = v / (math.pi * WHEEL_DIAMETER)
    return base - delta / 2.0, base + delta / 2.0


def drive(sc, route: np.ndarray, beams: int, seed: int = 0, dwell_s: float = 3.0):
    """Yields (truth (3,), OdomReading, ScanReading) per tick along the route, stopping dwell_s at each waypoint."""
    world = World.from_scenario(sc, np.random.default_rng([seed, 0]))
    laser_rng = np.random.default_rng([seed, 1])
    laser = sensors.LaserConfig(beams=beams)
    dt = 1.0 / sc.rate
    target, dwell = 0, 0.0
    while target < len(route):
        p = world.platform
        odom = sensors.odom_message(world)
        scan = sensors.scan_message(world, laser, laser_rng)
        yield (np.array([p.x, p.y, p.theta]),
               OdomReading(np.array([odom["dist_left"], odom["dist_right"]]), np.array([odom["v_left"], odom["v_right"]]), dt),
               ScanReading(scan["ranges"], scan["angle_min"], scan["angle_increment"], scan["range_max"]))
        to_goal = route[target] - np.array([p.x, p.y])
        dist = float(np.linalg.norm(to_goal))
        if dist < 0.05:
            v = omega = 0.0
            dwell += dt
            if dwell >= dwell_s:
                target, dwell = target + 1, 0.0
        else:
            err = float(wrap_angle(math.atan2(to_goal[1], to_goal[0]) - p.theta))
            v = min(V_MAX, 0.8 * dist) * max(0.0, math.cos(err)) ** 2
            omega = float(np.clip(1.2 * err, -1.0, 1.0))
        world.step(Commands(wheels=wheel_command(v, omega), qd=np.zeros(7), close=False), dt)


def error_stats(errors: np.ndarray) -> tuple[float, float, float]:
    pos = np.hypot(errors[:, 0], errors[:, 1])
    return float(np.sqrt(np.mean(pos**2))), float(pos.max()), math.degrees(float(np.sqrt(np.mean(errors[:, 2] ** 2))))


def run(scenario_path, beams: int, seed: int):
    sc = load_scenario(scenario_path)
    lines = map_lines_from_segments(np.array([[w.start, w.end] for w in sc.walls]))
    params = LocalizerParams()
    std = np.array([0.2, 0.2, math.radians(5.0)])  # the service's default --initial-std
    ekf = initial_state(sc.robot.start, std)
    odo = initial_state(sc.robot.start, std)
    e_ekf, e_odo, times, matched, tracking, nees = [], [], [], [], [], []
    for truth, odom, scan in drive(sc, PAPER_ROUTE, beams, seed):
        t0 = time.perf_counter()
        ekf, rep = localize_step(ekf, odom, scan, lines, params)
        times.append(time.perf_counter() - t0)
        odo, _ = localize_step(odo, odom, None, lines, params)
        for est, out in ((ekf, e_ekf), (odo, e_odo)):
            e = est.mean - truth
            e[2] = float(wrap_angle(e[2]))
            out.append(e)
        matched.append(rep.lines_matched)
        tracking.append(rep.tracking)
        nees.append(float(e_ekf[-1] @ np.linalg.solve(ekf.cov, e_ekf[-1])))
    return np.array(e_ekf), np.array(e_odo), np.array(times), np.array(matched), np.array(tracking), np.array(nees)


def bench_cast(n: int = 2000):
    rng = np.random.default_rng(0)
    seg = rng.uniform(0, 8, (40, 2, 2))
    circ = np.column_stack([rng.uniform(0, 8, (5, 2)), np.full(5, 0.3)])
    angles = np.linspace(-math.pi / 2, math.pi / 2, 361)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        cast_scan(np.array([4.0, 3.0]), 0.3, angles, seg, circ, 8.0)
        times.append(time.perf_counter() - t0)
    return np.array(times[50:])


def live(endpoint: str, robot: str, max_wall: float) -> None:
    """Error figures of a running mission, EKF beside odometry alone, matched by tick."""
    import threading

    import zenoh

    from shared.bus import Bus, BusSettings

    lock = threading.Lock()
    by_key: dict[str, dict[int, dict]] = {"truth/state": {}, "state/pose": {}, "telemetry/localization/odometry": {}}
    last_seen = [time.monotonic()]

    def store(key):
        def on_message(_suffix, msg):
            if msg.get("tick") is not None:
                with lock:
                    by_key[key][msg["tick"]] = msg
                    last_seen[0] = time.monotonic()
        return on_message

    t0 = time.monotonic()
    bus = Bus(BusSettings(robot=robot, mode="client", connect=[endpoint]), name="bench_localization")
    for attempt in range(60):  # the mission's router may still be starting
        try:
            bus.open()
            break
        except zenoh.ZError as exc:  # nothing listens yet
            if attempt == 59:
                raise SystemExit(f"cannot reach {endpoint}: {exc}")
            time.sleep(0.5)
    try:
        for key in by_key:
            bus.subscribe(key, store(key))
        while time.monotonic() - t0 < max_wall:
            time.sleep(0.5)
            with lock:
                idle = time.monotonic() - last_seen[0]
                n = len(by_key["truth/state"])
            if n and idle > 5.0:
                break
    finally:
        bus.close()
    with lock:
        ticks = sorted(set(by_key["truth/state"]) & set(by_key["state/pose"]) & set(by_key["telemetry/localization/odometry"]))
        rows = [(by_key["truth/state"][t], by_key["state/pose"][t], by_key["telemetry/localization/odometry"][t]) for t in ticks]
    if not rows:
        print("no ticks with truth, pose and odometry telemetry received")
        return
    def errs(i):
        out = np.array([[r[i]["x"] - r[0]["x"], r[i]["y"] - r[0]["y"], float(wrap_angle(r[i]["theta"] - r[0]["theta"]))] for r in rows])
        return error_stats(out)
    a, b = errs(1), errs(2)
    path = sum(math.hypot(rows[k + 1][0]["x"] - rows[k][0]["x"], rows[k + 1][0]["y"] - rows[k][0]["y"]) for k in range(len(rows) - 1))
    print(f"live {endpoint} robot {robot}: {len(rows)} ticks (ticks {ticks[0]}..{ticks[-1]}), platform path {path:.2f} m")
    print(f"EKF:            rms position {a[0]:.4f} m, max {a[1]:.4f} m, rms heading {a[2]:.3f} deg")
    print(f"odometry alone: rms position {b[0]:.4f} m, max {b[1]:.4f} m, rms heading {b[2]:.3f} deg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    parser.add_argument("--beams", type=int, default=181, choices=(181, 361))
    parser.add_argument("--seeds", type=int, default=3, help="number of drives (seeds 0..n-1)")
    parser.add_argument("--live", default=None, help="router endpoint of a running mission (mobman run)")
    parser.add_argument("--robot", default="mm1")
    parser.add_argument("--max-wall", type=float, default=1800.0, help="--live: stop listening after this many s")
    args = parser.parse_args()
    if args.live:
        live(args.live, args.robot, args.max_wall)
        return
    all_times = []
    print(f"scenario {args.scenario}, {args.beams} beams, route {PAPER_ROUTE.tolist()}")
    print(f"{'seed':>4} {'ticks':>5} | {'EKF rms/max pos [m]':>20} {'rms head [deg]':>14} | "
          f"{'odometry rms/max pos [m]':>24} {'rms head [deg]':>14} | lines/scan  tracking  mean NEES")
    for seed in range(args.seeds):
        e_ekf, e_odo, times, matched, tracking, nees = run(args.scenario, args.beams, seed)
        a, b = error_stats(e_ekf), error_stats(e_odo)
        all_times.append(times)
        print(f"{seed:>4} {len(times):>5} | {a[0]:>9.4f} / {a[1]:.4f} {a[2]:>14.3f} | "
              f"{b[0]:>12.4f} / {b[1]:.4f} {b[2]:>14.3f} | {matched.mean():>10.2f}  {tracking.mean():>7.0%}  {nees[20:].mean():>9.2f}")
    t = np.concatenate(all_times) * 1e3
    print(f"localize_step per scan: median {np.median(t):.3f} ms, p99 {np.percentile(t, 99):.3f} ms (n={t.size})")
    c = bench_cast() * 1e3
    print(f"cast_scan 361 beams x 40 segments + 5 circles: median {np.median(c):.3f} ms, p99 {np.percentile(c, 99):.3f} ms")


if __name__ == "__main__":
    main()
