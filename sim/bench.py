"""``mobman bench`` stage: the simulator tick with every sensor on, and with them off (its floor).

Run: python -m sim.bench [--quick]. The world, its error models and the sensor streams are built
as ``sim.service.Simulator`` builds them (default scenario, its seed); the commands drive the
platform and the arm so the scene moves. Rows: tick with sensors on (floor: off), the camera
frame and the laser scan alone.
"""

from __future__ import annotations

import numpy as np

from shared import codec
from shared.benchmark import Row, row, stage_main, time_calls
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import errors, sensors
from sim.camera import CameraModel, render_camera
from sim.world import Commands, World


def run(quick: bool) -> list[Row]:
    sc = load_scenario(DEFAULT_SCENARIO)
    cfg, seed, dt = sc.sensors, sc.seed, 1.0 / sc.rate
    errs = errors.draw_errors(cfg, 181, np.random.default_rng([seed, 3]))
    world = World.from_scenario(errors.world_from_map(sc, cfg, np.random.default_rng([seed, 4])),
                                np.random.default_rng([seed, 0]))
    laser = sensors.LaserConfig(range_max=cfg.laser_range_max, resolution=cfg.laser_resolution, range_std=cfg.laser_noise)
    laser_rng, camera_rng = np.random.default_rng([seed, 1]), np.random.default_rng([seed, 2])
    model = CameraModel(errs.camera_K) if cfg.camera_intrinsics > 0.0 else None

    def physics(k: int) -> None:
        u = 0.3 + 0.1 * np.sin(k / 20.0)
        world.step(Commands(wheels=(u, 0.9 * u), qd=0.2 * np.sin(k / 15.0 + np.arange(7)), close=False), dt)
        for msg in (sensors.odom_message(world), sensors.joints_message(world), sensors.gripper_message(world),
                    sensors.truth_state(world)):
            codec.encode(msg)
        world.drain_events()

    def scan(_k: int) -> None:
        codec.encode(sensors.scan_message(world, laser, laser_rng, cfg, errs.laser, dt))

    def camera(_k: int) -> None:
        image = render_camera(world.scenario, world.objects, sensors.camera_pose(world), camera_rng, model=model)
        codec.encode(sensors.camera_message(errors.add_pixel_noise(image, cfg.camera_noise, camera_rng)))

    def tick(k: int) -> None:
        physics(k)
        scan(k)
        camera(k)

    n = 150 if quick else 1000
    # The parts first, the whole tick last: the first loop of a process also pays its warm-up.
    off, cam, las = time_calls(physics, n), time_calls(camera, n), time_calls(scan, n)
    on = time_calls(tick, n)
    return [
        row("sim tick, every sensor on", on, floor="sim tick, sensors off",
            note="World.step + odom, joints, gripper, truth, 181-beam scan, camera, msgpack"),
        row("sim tick, sensors off", off, note="World.step + odom, joints, gripper, truth"),
        row("  camera frame (render + encode)", cam, floor="sim tick, sensors off"),
        row("  laser scan (cast + errors + encode)", las, floor="sim tick, sensors off"),
    ]


if __name__ == "__main__":
    raise SystemExit(stage_main(run))
