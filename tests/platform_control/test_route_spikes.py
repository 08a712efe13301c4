"""The route layer's scan filters: single-beam spikes go, a wall seen at a grazing angle stays whole
(``without_spikes``); a return between its neighbours on a depth edge, a mixed pixel, is flagged
(``between_neighbours``) and never remembered as an obstacle."""

import numpy as np

from services.platform_control.obstacles import between_neighbours, without_spikes
from shared.sensor_config import PROFILES
from sim import errors

RANGE_MAX = 8.0


def test_a_spike_nearer_or_farther_than_both_neighbours_is_dropped():
    r = np.array([3.0, 3.0, 1.2, 3.0, 3.0, 5.5, 3.0, 3.0])  # dust at beam 2, a stray far return at beam 5
    out = without_spikes(r, RANGE_MAX)
    assert out[2] == RANGE_MAX and out[5] == RANGE_MAX
    assert np.array_equal(np.delete(out, [2, 5]), np.delete(r, [2, 5]))


def test_a_grazing_wall_and_a_step_between_two_surfaces_are_kept():
    angles = np.radians(np.arange(0, 80, 1.0))
    grazing = 1.0 / np.cos(angles)  # a wall 1 m away: the range grows fast, monotonically, towards 80 deg
    assert np.array_equal(without_spikes(grazing, RANGE_MAX), grazing)
    step = np.array([2.0, 2.0, 2.0, 3.1, 4.0, 4.0])  # a return between the two sides of a depth edge
    assert np.array_equal(without_spikes(step, RANGE_MAX), step)


def test_no_returns_are_left_alone():
    r = np.array([RANGE_MAX, 2.0, RANGE_MAX])  # a lone return between two no-returns is nearer than both
    out = without_spikes(r, RANGE_MAX)
    assert out[0] == RANGE_MAX and out[2] == RANGE_MAX


def test_a_return_between_the_two_sides_of_a_depth_edge_is_flagged_and_nothing_else():
    step = np.array([2.0, 2.0, 2.0, 3.1, 4.0, 4.0])  # beam 3 reports a range between the table and the wall
    assert between_neighbours(step, RANGE_MAX).tolist() == [False, False, False, True, False, False]
    edge = np.array([2.0, 2.0, 2.0, 4.0, 4.0, 4.0])  # the same edge without a mixed pixel: both sides are real
    assert not between_neighbours(edge, RANGE_MAX).any()
    flat = 2.0 + 0.01 * np.sin(np.arange(20.0))  # a surface with noise
    assert not between_neighbours(flat, RANGE_MAX).any()
    near_no_echo = np.array([2.0, 3.0, RANGE_MAX])  # a neighbour without a return says nothing of an edge
    assert not between_neighbours(near_no_echo, RANGE_MAX).any()


def test_the_simulators_mixed_pixels_are_all_flagged():
    # the realistic LMS291 model on scans across depth edges: every return it moved between two
    # surfaces is flagged, except one so near the other surface that it stands beside it (within the
    # speckle gap, under 0.25 m here: the map's inflation of that surface covers it); returns it
    # left alone are never flagged
    cfg = PROFILES["realistic"]
    rng = np.random.default_rng(3)
    exact = np.repeat([2.0, 4.5, 1.5, 6.0, 3.0], 12)  # five surfaces, four depth edges, 60 beams
    moved = flagged = wrong = 0
    for _ in range(200):
        noisy = errors._mixed_pixels(exact.copy(), exact, exact >= RANGE_MAX, cfg.laser_mixed_pixels, rng)
        flags = between_neighbours(noisy, RANGE_MAX)
        mixed = np.abs(noisy - exact) > 1e-9  # moved off the surface the beam belonged to (no noise here)
        moved += int(mixed.sum())
        flagged += int((flags & mixed).sum())
        wrong += int((flags & ~mixed).sum())
        for i in np.nonzero(mixed & ~flags)[0]:
            assert min(abs(noisy[i] - noisy[i - 1]), abs(noisy[i] - noisy[i + 1])) < 0.25, (i, noisy[i - 1:i + 2])
    assert moved > 300  # about one edge in two, four edges, 200 scans
    assert flagged >= 0.8 * moved and wrong == 0  # 86 % here: the rest stand beside a surface
