"""Unit tests of the stop-latency helpers the fault tests judge by (no Docker needed)."""

from tests.compose.watch import Sample, arm_still, last_before, platform_still, stays, stop_latency


def moving_then_still(t_stop: float) -> list[Sample]:
    """A platform at 0.5 m/s that is at rest from sim time t_stop on; received = sim time + 0.1 s."""
    out = []
    for i in range(40):
        t = i * 0.05
        v = 0.5 if t < t_stop else 0.0
        out.append(Sample(t + 0.1, {"t": t, "v": v, "omega": 0.0, "qd": [0.0] * 7}))
    return out


def test_latency_counts_from_the_last_sample_before_the_fault():
    samples = moving_then_still(t_stop=1.0)
    lat = stop_latency(samples, fault_at=0.62, still=platform_still)  # last sample before: t = 0.5
    assert lat.sim_s == 0.5
    assert lat.wall_s == round(1.1 - 0.62, 3)


def test_no_rest_gives_none():
    samples = moving_then_still(t_stop=99.0)
    assert stop_latency(samples, fault_at=0.5, still=platform_still) == (None, None)


def test_passing_through_zero_is_not_rest():
    samples = moving_then_still(t_stop=1.0)
    # a sample at rest at t = 0.6, then moving again until t = 1.0
    samples[12] = Sample(samples[12].received, dict(samples[12].msg, v=0.0))
    lat = stop_latency(samples, fault_at=0.52, still=platform_still)  # last sample before: t = 0.4
    assert lat.sim_s == 0.6


def test_moving_at_the_end_of_the_window_gives_none():
    samples = moving_then_still(t_stop=1.0)
    assert stop_latency(samples, fault_at=0.5, still=platform_still, until=0.9) == (None, None)


def test_stays_needs_samples_and_all_still():
    samples = moving_then_still(t_stop=1.0)
    assert stays(samples, 1.2, 2.0, platform_still)
    assert not stays(samples, 0.9, 2.0, platform_still)
    assert not stays(samples, 10.0, 11.0, platform_still)  # empty window proves nothing


def test_arm_still_uses_the_fastest_joint():
    assert arm_still({"qd": [0.0] * 7})
    assert not arm_still({"qd": [0.0] * 6 + [-0.01]})


def test_last_before_is_the_state_when_the_fault_happened():
    samples = moving_then_still(t_stop=1.0)
    assert last_before(samples, 0.62)["t"] == 0.5
    assert last_before(samples, 0.0) is None
