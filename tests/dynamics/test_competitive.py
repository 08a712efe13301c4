"""Eq. 3: competitive dynamics — convergence, fixed points, stability, bounds."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.dynamics.competitive import competitive_rates, integrate_competition
from shared.dynamics.exceptions import DynamicsError, ShapeError


def run(w, alpha, gamma, tau=0.2, dt=0.05, seconds=10.0, **kw):
    w = np.asarray(w, float)
    for _ in range(int(round(seconds / dt))):
        w = integrate_competition(w, alpha, gamma, tau, dt, **kw)
    return w


def test_rates_match_hand_computed_eq3():
    # b0: 0.5(0.5 - 0.125) - 0.4*0.3^2*0.5 = 0.1875 - 0.018 = 0.1695; / tau 0.5 = 0.339
    # b1: -0.2(0.3 - 0.027) - 1.0*0.25*0.3 = -0.0546 - 0.075 = -0.1296; / 0.5 = -0.2592
    rates = competitive_rates([0.5, 0.3], [0.5, -0.2], [[0.0, 1.0], [0.4, 0.0]], 0.5)
    assert rates == pytest.approx([0.339, -0.2592])


def test_single_step_is_exact_solution_of_uncoupled_equation():
    # dw/dt = (alpha/tau)(w - w^3), logistic in w^2: w(t)^2 = 1 / (1 + (1/w0^2 - 1) e^{-2 alpha t / tau})
    alpha, tau, w0, t = 0.7, 0.3, 0.2, 0.4
    expected = 1.0 / math.sqrt(1.0 + (1.0 / w0**2 - 1.0) * math.exp(-2.0 * alpha * t / tau))
    w = integrate_competition([w0], [alpha], [[0.0]], tau, t, max_substep=10.0)
    assert w[0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("w0", [0.05, -0.05, 0.9, -0.9])
def test_positive_advantage_without_competition_goes_to_plus_minus_one(w0):
    w = run([w0], [0.5], [[0.0]])
    assert w[0] == pytest.approx(math.copysign(1.0, w0), abs=1e-6)


@pytest.mark.parametrize("w0", [0.999, -0.7, 0.3])
def test_negative_advantage_goes_to_zero(w0):
    w = run([w0], [-0.5], [[0.0]])
    assert abs(w[0]) < 1e-6


def test_plus_one_is_a_fixed_point_for_any_alpha_and_unstable_for_negative_alpha():
    assert integrate_competition([1.0], [-0.5], [[0.0]], 0.2, 0.05)[0] == 1.0
    w = run([1.0], [-0.5], [[0.0]], noise_std=0.01, rng=np.random.default_rng(0))
    assert abs(w[0]) < 0.05


def test_gamma_greater_than_alpha_switches_the_competed_behaviour_off():
    # behaviour 0 acts on 1 with gamma_{0,1} = 1.0 > alpha_1 = 0.5
    w = run([0.5, 0.9], [0.5, 0.5], [[0.0, 1.0], [0.0, 0.0]])
    assert w[0] == pytest.approx(1.0, abs=1e-6)
    assert abs(w[1]) < 1e-4


def test_gamma_smaller_than_alpha_gives_the_coexistence_fixed_point():
    # w0 = 1, then w1* = sqrt(1 - gamma/alpha) = sqrt(0.5)
    w = run([0.5, 0.2], [0.5, 0.5], [[0.0, 0.25], [0.0, 0.0]])
    assert w[0] == pytest.approx(1.0, abs=1e-6)
    assert w[1] == pytest.approx(math.sqrt(0.5), abs=1e-5)


def _jacobian(w, alpha, gamma, tau, eps=1e-6):
    w = np.asarray(w, float)
    J = np.empty((len(w), len(w)))
    for j in range(len(w)):
        dw = np.zeros(len(w))
        dw[j] = eps
        J[:, j] = (competitive_rates(w + dw, alpha, gamma, tau) - competitive_rates(w - dw, alpha, gamma, tau)) / (2 * eps)
    return J


def test_fixed_points_and_stability_match_large_christensen_bajcsy():
    alpha, tau = np.array([0.5, 0.4]), 0.2
    # mutual competition: gamma_{0,1} = 0.8 > alpha_1, gamma_{1,0} = 0.8 > alpha_0 -> bistable
    gamma = np.array([[0.0, 0.8], [0.8, 0.0]])
    for fp in ([1.0, 0.0], [0.0, 1.0], [0.0, 0.0]):
        assert np.allclose(competitive_rates(fp, alpha, gamma, tau), 0.0)
    # (1, 0): eigenvalues -2 alpha_0 / tau and (alpha_1 - gamma_{0,1}) / tau, both < 0: stable
    ev = np.sort(np.linalg.eigvals(_jacobian([1.0, 0.0], alpha, gamma, tau)).real)
    assert ev == pytest.approx(np.sort([-2 * 0.5 / tau, (0.4 - 0.8) / tau]), abs=1e-5)
    # (0, 0): eigenvalues alpha_b / tau > 0: unstable
    ev0 = np.sort(np.linalg.eigvals(_jacobian([0.0, 0.0], alpha, gamma, tau)).real)
    assert ev0 == pytest.approx([0.4 / tau, 0.5 / tau], abs=1e-5)
    # the simulation selects the winner by its start, as the analysis predicts for the bistable case
    assert run([0.6, 0.3], alpha, gamma) == pytest.approx([1.0, 0.0], abs=1e-4)
    assert run([0.3, 0.6], alpha, gamma) == pytest.approx([0.0, 1.0], abs=1e-4)


def test_same_trajectory_from_10_hz_to_1_khz():
    alpha, gamma = [0.5, 0.5], [[0.0, 0.25], [0.6, 0.0]]
    ends = [run([0.1, 0.15], alpha, gamma, tau=0.1, dt=dt, seconds=1.0) for dt in (0.1, 0.05, 0.01, 0.001)]
    for e in ends[:-1]:
        assert e == pytest.approx(ends[-1], abs=1e-2)


def test_stable_with_a_time_constant_far_below_the_step():
    # tau = 1 ms at 10 Hz: explicit Euler would explode, the exact scheme lands on the fixed point
    w = integrate_competition([0.3, 0.3], [0.5, 0.5], [[0.0, 1.0], [0.0, 0.0]], 0.001, 0.1)
    assert w[0] == pytest.approx(1.0, abs=1e-6) and abs(w[1]) < 1e-3


def test_noise_is_seeded_and_kicks_w_off_the_zero_fixed_point():
    a = run([0.0], [0.5], [[0.0]], seconds=5.0, noise_std=0.01, rng=np.random.default_rng(3))
    b = run([0.0], [0.5], [[0.0]], seconds=5.0, noise_std=0.01, rng=np.random.default_rng(3))
    assert a == pytest.approx(b)
    assert abs(a[0]) == pytest.approx(1.0, abs=0.05)
    assert run([0.0], [0.5], [[0.0]], seconds=5.0)[0] == 0.0  # without noise 0 stays 0


@settings(max_examples=300, deadline=None)
@given(
    w=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    alpha=st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3),
    gamma=st.lists(st.floats(-50.0, 50.0), min_size=9, max_size=9),
    tau=st.floats(1e-4, 10.0),
    dt=st.floats(1e-3, 0.1),
    noise=st.floats(0.0, 5.0),
    seed=st.integers(0, 2**31),
)
def test_w_never_leaves_the_unit_interval(w, alpha, gamma, tau, dt, noise, seed):
    out = integrate_competition(w, alpha, np.reshape(gamma, (3, 3)), tau, dt, noise_std=noise,
                                rng=np.random.default_rng(seed))
    assert np.isfinite(out).all()
    assert (np.abs(out) <= 1.0).all()


def test_bad_input_raises_named_errors():
    with pytest.raises(ShapeError):
        integrate_competition([0.1, 0.2], [0.5], [[0.0]], 0.2, 0.05)
    with pytest.raises(DynamicsError):
        integrate_competition([float("nan")], [0.5], [[0.0]], 0.2, 0.05)
    with pytest.raises(DynamicsError):
        integrate_competition([0.1], [0.5], [[0.0]], 0.0, 0.05)
    with pytest.raises(DynamicsError):
        integrate_competition([0.1], [0.5], [[0.0]], 0.2, -1.0)


def test_floor_keeps_a_switched_off_behaviour_ready_to_return():
    w = run([0.5], [-0.5], [[0.0]], seconds=20.0, w_floor=0.02)
    assert w[0] == pytest.approx(0.02)
    assert run([0.5], [-0.5], [[0.0]], seconds=20.0)[0] < 1e-10  # plain Eq. 3
