"""The route layer's scan filter: single-beam spikes go, a wall seen at a grazing angle stays whole."""

import numpy as np

from services.platform_control.obstacles import without_spikes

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
