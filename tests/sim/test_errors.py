"""The simulator's error models measured from generated data against their datasheet figures."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shared.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, parse_scenario, robot_map
from shared.sensor_config import PROFILES, SensorConfig, SensorConfigError, sensor_config
from sim import errors, sensors
from sim.platform import PlatformNoise, SimPlatformState, WheelCommand, WheelErrors, step_platform
from sim.world import Commands, World

SC = load_scenario(DEFAULT_SCENARIO)
REAL = PROFILES["realistic"]
IDEAL = PROFILES["ideal"]


def _scans(cfg: SensorConfig, n: int, seed: int = 1, exact_value: float = 3.0):
    """n scans of 181 beams all at exact_value m, with per-run constants of seed."""
    errs = errors.draw_errors(cfg, 181, np.random.default_rng([seed, 3]))
    rng = np.random.default_rng(seed)
    exact = np.full(181, exact_value)
    out = np.array([errors.corrupt_ranges(exact, 8.0, cfg.laser_noise, cfg.laser_resolution, cfg, errs.laser, rng)
                    for _ in range(n)])
    return out, errs


def test_default_profile_is_realistic_and_ideal_is_the_old_laser():
    assert SC.sensors == REAL
    assert IDEAL.laser_bias == IDEAL.laser_outliers == IDEAL.map_offset == 0.0 and IDEAL.laser_resolution == 0.01
    cfg = sensor_config({"profile": "ideal", "laser_bias": 0.005})
    assert cfg.profile == "ideal" and cfg.laser_bias == 0.005 and cfg.laser_pattern == 0.0


@pytest.mark.parametrize("table, field", [
    ({"profile": "perfect"}, "profile"),
    ({"laser_bias": 0.03, "laser_pattern": 0.01}, "laser_bias"),  # beyond the LMS291's ±35 mm
    ({"laser_outliers": 1.5}, "laser_outliers"),
    ({"laser_latency": [0.03, 0.01]}, "laser_latency"),
    ({"laser_mode": "16m"}, "laser_mode"),
    ({"odom_wheel_scale": 0.01}, "odom_wheel_scale"),
    ({"laser_noise": -1.0}, "laser_noise"),
    ({"lazer_noise": 0.01}, "lazer_noise"),
    ({"camera_latency": 1.5}, "camera_latency"),
])
def test_bad_sensor_fields_are_refused_by_name(table, field):
    with pytest.raises(SensorConfigError) as err:
        sensor_config(table)
    assert err.value.field == field


def test_scenario_names_the_bad_sensor_field_and_checks_unmapped_indices():
    data = {"name": "x", "seed": 1, "max_time": 1.0, "rate": 20.0, "robot": {"start": [1.0, 1.0, 0.0]},
            "sensors": {"laser_noise": "loud"}}
    with pytest.raises(ScenarioError, match=r"sensors\.laser_noise"):
        parse_scenario(data, "t.toml")
    data["sensors"] = {"unmapped_obstacles": [3]}
    with pytest.raises(ScenarioError, match="unmapped_obstacles"):
        parse_scenario(data, "t.toml")


def test_laser_noise_bias_and_pattern_from_generated_scans():
    cfg = replace(REAL, laser_outliers=0.0, laser_mixed_pixels=0.0)
    scans, errs = _scans(cfg, 400)
    err = scans - 3.0
    per_beam = err.mean(axis=0)
    # the per-beam mean is the bias plus that beam's fixed pattern; over the beams the bias
    assert abs(per_beam.mean() - errs.laser.bias) < 0.002
    assert np.all(np.abs(per_beam) <= cfg.laser_bias + cfg.laser_pattern + 0.003)  # within ±35 mm and then some noise
    assert np.max(np.abs(per_beam - errs.laser.bias)) > 0.5 * cfg.laser_pattern  # a real pattern
    noise = (err - per_beam).std()
    assert noise == pytest.approx(0.01, rel=0.05)  # 1 cm statistical error, mm resolution
    # the same seed draws the same constants (deterministic); another seed other ones
    again, _ = _scans(cfg, 400)
    assert np.array_equal(scans, again)
    assert _scans(cfg, 1, seed=2)[1].laser.bias != errs.laser.bias


def test_outlier_rate_about_one_percent():
    cfg = replace(REAL, laser_mixed_pixels=0.0)
    scans, errs = _scans(cfg, 500)
    far = np.abs(scans - 3.0) > 0.1  # 10 sigma away: an outlier, missing (8 m) or spurious (short)
    rate = far.mean()
    assert 0.008 < rate < 0.012, rate
    missing = (scans == 8.0).mean()
    assert 0.35 < missing / rate < 0.65  # about half no-return, half spurious


def test_mixed_pixels_at_depth_edges_only():
    cfg = replace(REAL, laser_outliers=0.0, laser_bias=0.0, laser_pattern=0.0, laser_noise=0.0)
    exact = np.where(np.arange(181) < 90, 2.0, 4.0)  # one depth edge between beams 89 and 90
    rng = np.random.default_rng(3)
    lasers = errors.LaserErrors(0.0, np.zeros(181))
    scans = np.array([errors.corrupt_ranges(exact, 8.0, 0.0, 0.001, cfg, lasers, rng) for _ in range(400)])
    between = (scans > 2.01) & (scans < 3.99)
    assert not between[:, :89].any() and not between[:, 91:].any()
    assert not np.any(between[:, 89] & between[:, 90])  # one beam per edge
    rate = between[:, 89:91].any(axis=1).mean()
    assert 0.4 < rate < 0.6, rate  # laser_mixed_pixels = 0.5 per edge
    assert 0.3 < between[:, 89].mean() / rate < 0.7  # either beam


def test_scan_latency_and_sweep_from_a_turning_base():
    # the base turns at 1 rad/s in front of a wall; a scan 10-30 ms old is as if the heading were older
    cfg = replace(REAL, laser_outliers=0.0, laser_mixed_pixels=0.0, laser_bias=0.0, laser_pattern=0.0,
                  laser_noise=0.0, laser_sweep=0.0)
    world = World.from_scenario(SC)
    world.prev_pose = np.array([1.0, 3.0, -0.05])  # 1 rad/s over the last 50 ms
    world.platform = replace(world.platform, theta=0.0)
    config = sensors.LaserConfig(range_std=0.0, resolution=0.001)
    rng = np.random.default_rng(5)
    now = sensors.scan_ranges(world, config, None)
    cands = np.arange(0.0, 0.0505, 0.001)
    aged = np.array([sensors.scan_ranges(_aged(world, a), config, None) for a in cands])
    ages = []
    for _ in range(100):
        r = sensors.scan_ranges(world, config, rng, cfg, errors.LaserErrors(0.0, np.zeros(181)))
        # the age that explains the scan best, on a 1 ms grid
        ages.append(cands[int(np.argmin(np.abs(aged - r).mean(axis=1)))])
    ages = np.array(ages)
    assert np.all((ages >= 0.009) & (ages <= 0.031)), ages.min()
    assert ages.mean() == pytest.approx(0.02, abs=0.002)
    assert not np.array_equal(now, r)


def _aged(world: World, age: float) -> World:
    p = errors.interpolate_pose(world.prev_pose, np.array([world.platform.x, world.platform.y, world.platform.theta]),
                                age / 0.05)
    out = World.from_scenario(world.scenario)
    out.platform = replace(out.platform, x=float(p[0]), y=float(p[1]), theta=float(p[2]))
    return out


def test_range_modes_match_the_datasheet():
    assert sensor_config({"laser_mode": "80m"}).laser_range_max == 80.0
    assert sensor_config({"laser_mode": "80m"}).laser_resolution == 0.01
    assert sensor_config({}).laser_range_max == 8.0 and sensor_config({}).laser_resolution == 0.001
    scans, _ = _scans(replace(REAL, laser_outliers=0.0, laser_mixed_pixels=0.0), 5)
    assert np.allclose(scans * 1000, np.round(scans * 1000))  # mm resolution


def test_map_error_within_bounds_and_unmapped_obstacle():
    world = errors.world_from_map(SC, REAL, np.random.default_rng(9))
    for w_map, w_world in zip(SC.walls, world.walls):
        e = w_map.end - w_map.start
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        mid_shift = abs(((w_world.start + w_world.end) / 2 - (w_map.start + w_map.end) / 2) @ n)
        e2 = w_world.end - w_world.start
        turn = abs(math.degrees(math.atan2(e[0] * e2[1] - e[1] * e2[0], e @ e2)))
        assert mid_shift <= 0.02 + 1e-9 and turn <= 0.3 + 1e-9
    shifts = [np.abs(a.center - b.center).max() for a, b in zip(SC.obstacles, world.obstacles)]
    assert max(shifts) <= 0.02 and max(shifts) > 0.002
    assert world.objects == SC.objects and world.tasks == SC.tasks
    assert errors.world_from_map(SC, IDEAL, np.random.default_rng(9)) is SC
    sc = replace(SC, sensors=replace(REAL, unmapped_obstacles=(2,)))
    m = robot_map(sc)
    assert len(m.obstacles) == len(SC.obstacles) - 1 and m.obstacles == [SC.obstacles[0], SC.obstacles[1]] + SC.obstacles[3:]


def _drive(wheel_errors: WheelErrors | None, u: tuple[float, float], n: int = 400, dt: float = 0.05):
    st = SimPlatformState(0.0, 0.0, 0.0)
    for k in range(n):
        st, _ = step_platform(st, WheelCommand(u[0], u[1], k * dt), k * dt, dt, 0.0, 0.0, PlatformNoise.zero(), wheel_errors)
    return st


def test_odometry_wheel_scale_and_track_width_from_driving():
    odo = errors.draw_errors(REAL, 181, np.random.default_rng([4, 3])).odometry
    assert np.all((np.abs(odo.wheel_scale) >= 0.005) & (np.abs(odo.wheel_scale) <= 0.01))
    assert 0.01 <= abs(odo.track_scale) <= 0.03
    assert abs(odo.gyro_bias) <= REAL.gyro_bias
    scale = float(odo.wheel_scale[0])
    straight = _drive(WheelErrors(np.array([scale, scale]), odo.track_scale, 0.0, 0.0), (0.5, 0.5))
    measured = (straight.dist_left + straight.dist_right) / 2
    assert straight.x / measured - 1 == pytest.approx(scale, abs=1e-9)
    # unequal wheels: the base curves although odometry says straight
    assert abs(_drive(WheelErrors(odo.wheel_scale, 0.0, 0.0, 0.0), (0.5, 0.5)).theta) > 0.01
    turn = _drive(WheelErrors(np.zeros(2), odo.track_scale, 0.0, 0.0), (-0.1, 0.1), n=40)
    measured_turn = (turn.dist_right - turn.dist_left) / 0.54
    assert measured_turn / turn.theta - 1 == pytest.approx(odo.track_scale, abs=1e-6)
    assert turn.yaw_rate == pytest.approx(turn.omega / (1 + odo.track_scale), rel=1e-6)


def test_slip_grows_with_acceleration_and_gyro_is_biased():
    rng = np.random.default_rng(2)
    base = WheelErrors(np.zeros(2), 0.0, 0.05, 0.004)
    st = SimPlatformState(0.0, 0.0, 0.0)
    calm = []
    for _ in range(200):
        noise = PlatformNoise.draw(rng)
        accelerating, _ = step_platform(st, WheelCommand(2.0, 2.0, 0.0), 0.0, 0.05, 0.0, 0.0, noise, base)
        steady_state = replace(st, v=0.5)
        steady, _ = step_platform(steady_state, WheelCommand(0.5 / (math.pi * 0.48), 0.5 / (math.pi * 0.48), 0.0),
                                  0.0, 0.05, 0.0, 0.0, noise, base)
        calm.append((accelerating.x / accelerating.dist_left - 1, steady.x / steady.dist_left - 1))
    acc, ste = np.array(calm).T
    assert acc.std() > 1.5 * ste.std()
    assert steady.yaw_rate - steady.omega == pytest.approx(0.004 + noise.gyro, abs=0.02)


def test_joint_encoder_noise_and_ideal_is_exact():
    world = World.from_scenario(SC)
    rng = np.random.default_rng(0)
    q = np.array([sensors.joints_message(world, 1e-4, rng)["q"] - world.arm.q for _ in range(2000)])
    assert q.std() == pytest.approx(1e-4, rel=0.05)
    assert np.array_equal(sensors.joints_message(world, 0.0, rng)["q"], world.arm.q)


def test_camera_brightness_and_extra_noise():
    gains = [errors.brightness_gain(REAL, t, 0.3) for t in np.arange(0.0, 40.0, 0.05)]
    assert max(gains) <= 1 + REAL.camera_brightness + 1e-9 and min(gains) >= 1 - REAL.camera_brightness - 1e-9
    assert max(gains) - min(gains) > REAL.camera_brightness
    flat = np.full((240, 320, 3), 128, np.uint8)
    noisy = errors.add_pixel_noise(flat, 3.0, np.random.default_rng(1)).astype(float)
    assert noisy.std() == pytest.approx(3.0, rel=0.1)
    K = errors.draw_errors(REAL, 181, np.random.default_rng(3)).camera_K
    from shared.robot import camera_matrix

    rel = np.abs(K[[0, 1, 0, 1], [0, 1, 2, 2]] / camera_matrix()[[0, 1, 0, 1], [0, 1, 2, 2]] - 1)
    assert np.all(rel <= REAL.camera_intrinsics) and rel.max() > 0.002


def test_ideal_world_steps_as_before():
    # the ideal profile leaves every stream and the world as they were: no extra draws, no offsets
    a = World.from_scenario(SC, np.random.default_rng([7, 0]))
    b = World.from_scenario(errors.world_from_map(SC, IDEAL, np.random.default_rng(1)), np.random.default_rng([7, 0]))
    for _ in range(50):
        a.step(Commands(wheels=(0.3, 0.4)), 0.05)
        b.step(Commands(wheels=(0.3, 0.4)), 0.05)
    assert (a.platform.x, a.platform.theta) == (b.platform.x, b.platform.theta)
    config = sensors.LaserConfig()
    ra = sensors.scan_ranges(a, config, np.random.default_rng(1))
    rb = sensors.scan_ranges(b, config, np.random.default_rng(1), IDEAL, errors.LaserErrors(0.0, np.zeros(181)))
    assert np.array_equal(ra, rb)
