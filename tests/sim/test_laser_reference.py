"""The one-pass swept scan (sim/sensors.py, sim/laser.cast_beams) against the reference: one cast_scan
call per sweep chunk, as the simulator did before issue 21. Ranges within 1 mm (they are in fact
bit-identical: the same arithmetic per beam)."""

from __future__ import annotations

import numpy as np
import pytest

from shared.scenario import DEFAULT_SCENARIO, load_scenario
from sim import sensors
from sim.laser import cast_beams, cast_scan
from sim.world import Commands, World

TOLERANCE_M = 1e-3


def reference_exact_scan(world: World, config: sensors.LaserConfig, latency: float, sweep: float, dt: float) -> np.ndarray:
    """The pre-issue-21 caster: the scenario's geometry rebuilt and one cast per chunk."""
    circles = world.scenario.circles()
    movers = world.movers()
    if len(movers):
        circles = np.vstack([circles, np.column_stack([movers, world.mover_radii()])])
    segments, angles = world.scenario.segments(), config.angles()
    if latency <= 0.0 and sweep <= 0.0:
        origin, heading = sensors.laser_pose(world)
        return cast_scan(origin, heading, angles, segments, circles, config.range_max)
    out = np.empty(angles.shape)
    for chunk in np.array_split(np.arange(angles.size), sensors.SWEEP_CHUNKS):
        age = latency + sweep * (1.0 - (chunk.mean() / max(angles.size - 1, 1)))
        origin, heading = sensors.laser_pose(world, min(age / dt, 1.0))
        out[chunk] = cast_scan(origin, heading, angles[chunk], segments, circles, config.range_max)
    return out


@pytest.mark.parametrize("scenario", ["paper.toml", "mover-crossing.toml"])
@pytest.mark.parametrize("beams", [181, 361])
def test_swept_scan_matches_the_per_chunk_reference(scenario, beams):
    world = World.from_scenario(load_scenario(DEFAULT_SCENARIO.parent / scenario))
    config = sensors.LaserConfig(beams=beams)
    rng = np.random.default_rng(4)
    for k in range(60):  # driving and turning, so the sweep's poses differ
        world.step(Commands(wheels=(0.5, 0.3 + 0.4 * np.sin(k / 7.0)), qd=np.zeros(7), close=False), 0.05)
        for latency, sweep in ((0.0, 0.0), (float(rng.uniform(0.01, 0.03)), 0.0133), (0.0, 0.0133)):
            fast = sensors._exact_scan(world, config, latency, sweep, 0.05)
            ref = reference_exact_scan(world, config, latency, sweep, 0.05)
            assert np.max(np.abs(fast - ref)) <= TOLERANCE_M


def test_cast_beams_with_one_origin_is_cast_scan():
    rng = np.random.default_rng(0)
    seg = rng.uniform(0, 8, (30, 2, 2))
    circ = np.column_stack([rng.uniform(0, 8, (4, 2)), np.full(4, 0.3)])
    angles = np.linspace(-np.pi / 2, np.pi / 2, 181)
    origin = np.array([4.0, 3.0])
    a = cast_scan(origin, 0.4, angles, seg, circ, 8.0)
    b = cast_beams(np.tile(origin, (181, 1)), 0.4 + angles, seg, circ, 8.0)
    np.testing.assert_array_equal(a, b)
    assert (a < 8.0).any()  # some beams hit something: the comparison is not of two empty scans
