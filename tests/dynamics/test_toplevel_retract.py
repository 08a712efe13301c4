"""Eq. 1-2, 4-7 (upper level) and Eq. 33 (retract)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.dynamics import TopLevelParams, fuse_joint_velocities, fuse_platform_motion, retract_velocity
from shared.dynamics.competitive import integrate_competition
from shared.dynamics.exceptions import ParameterError, ShapeError
from shared.dynamics.toplevel import (
    ACQUISITION,
    MOBILE,
    RETRACT,
    acquisition_advantage,
    mobile_advantage,
    retract_advantage,
    retract_mobile_interaction,
    toplevel_competition,
)

P = TopLevelParams()
HOME = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])


def test_advantages_by_hand():
    p = TopLevelParams(k_alpha_mobile=2.0, d_threshold_mobile=0.1, k_alpha_manip=3.0, d_threshold_manip=0.5)
    assert mobile_advantage(1.1, p) == pytest.approx(math.tanh(2.0))  # Eq. 4
    assert acquisition_advantage(0.3, p) == pytest.approx(math.tanh(0.6))  # Eq. 5: -tanh(3 * -0.2)
    assert retract_advantage(0.3, p) == pytest.approx(-math.tanh(0.6))  # Eq. 6


def test_retract_mobile_interaction_by_hand():
    q = HOME.copy()
    q[0] += 0.3
    q[3] += 0.4  # |dq| = 0.5
    expected = P.gamma_retract_scale * 0.5 * (1.0 + math.tanh(P.k_gamma_retract * (0.5 - P.epsilon_q)))
    assert retract_mobile_interaction(q, HOME, P) == pytest.approx(expected)
    assert retract_mobile_interaction(HOME, HOME, P) < 0.5  # at home: retract lets mobile run


def test_competition_layout():
    comp = toplevel_competition(2.0, HOME, HOME, P)
    assert comp.alpha[MOBILE] > 0 and comp.alpha[ACQUISITION] < 0 and comp.alpha[RETRACT] > 0
    assert np.count_nonzero(comp.gamma) == 1 and comp.gamma[RETRACT, MOBILE] > 0


def test_far_arm_out_suppresses_mobile_then_releases_it_at_home():
    q_out = HOME + 1.0
    comp = toplevel_competition(3.0, q_out, HOME, P)
    w = np.array([0.9, 0.0, 0.9])
    for _ in range(100):
        w = integrate_competition(w, comp.alpha, comp.gamma, 0.3, 0.05)
    assert abs(w[MOBILE]) < 1e-3 and w[RETRACT] == pytest.approx(1.0, abs=1e-4)
    comp = toplevel_competition(3.0, HOME, HOME, P)
    w[MOBILE] = 0.05
    for _ in range(100):
        w = integrate_competition(w, comp.alpha, comp.gamma, 0.3, 0.05)
    assert w[MOBILE] > 0.9


def test_mobile_comes_back_on_when_the_base_drifts_off_the_stand_point():
    # Fig. 6 / Section V-B: at the table Mobile is off and Acquisition on; the base drifts 0.3 m
    # away (d_tar above d_threshold_mobile): Eq. 4 turns Mobile back on (the paper's noise lets
    # it leave w = 0), and when the base is back, Mobile goes off again. Retract stays off, so
    # gamma_retract,mobile does not hold Mobile down even with the arm far from home.
    cp = P.competition
    rng = np.random.default_rng(3)
    q_out = HOME + 0.8
    w = np.array([0.0, 1.0, 0.0])

    def run(d_tar, seconds):
        nonlocal w
        comp = toplevel_competition(d_tar, q_out, HOME, P)
        for _ in range(int(seconds / 0.05)):
            w = integrate_competition(w, comp.alpha, comp.gamma, cp.tau, 0.05, noise_std=cp.noise_std, rng=rng)
        return np.abs(w)

    assert run(0.02, 2.0)[MOBILE] < 0.05
    drifted = run(0.3, 6.0)
    assert drifted[MOBILE] > 0.9 and drifted[ACQUISITION] > 0.9 and drifted[RETRACT] < 0.1
    assert run(0.02, 6.0)[MOBILE] < 0.1


def test_fusion_eq1_eq2():
    assert fuse_platform_motion(0.5, 2.0, -1.0) == (1.0, -0.5)
    assert fuse_platform_motion(-0.5, 2.0, -1.0) == (1.0, -0.5)  # |w|
    qd = fuse_joint_velocities(0.25, np.ones(7), 0.5, np.full(7, 2.0))
    assert qd == pytest.approx(np.full(7, 1.25))
    with pytest.raises(ShapeError):
        fuse_joint_velocities(1.0, np.ones(7), 1.0, np.ones(6))


def test_thresholds_are_checked():
    with pytest.raises(ParameterError):
        TopLevelParams(d_threshold_mobile=1.0, d_threshold_manip=0.5)


def test_retract_by_hand():
    q = HOME.copy()
    q[1] += 0.1  # |dq| = 0.1 < qd_max / lambda = 0.5 -> qd = lambda dq
    assert retract_velocity(q, HOME, 1.0, 0.5) == pytest.approx(HOME - q)
    q[1] = HOME[1] + 2.0  # far: saturates at qd_max
    qd = retract_velocity(q, HOME, 1.0, 0.5)
    assert qd[1] == pytest.approx(-0.5) and np.count_nonzero(qd) == 1
    assert np.all(retract_velocity(HOME, HOME, 1.0, 0.5) == 0.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7), st.floats(0.1, 5.0), st.floats(0.05, 2.0))
def test_retract_converges_and_never_exceeds_qd_max(q0, lam, qd_max):
    q = np.array(q0)
    dt = 0.05
    start = np.linalg.norm(HOME - q)
    for _ in range(int((start / qd_max + 12.0 / lam) / dt) + 10):
        qd = retract_velocity(q, HOME, lam, qd_max)
        assert np.linalg.norm(qd) <= qd_max * (1 + 1e-12)
        q = q + dt * qd
    assert np.linalg.norm(HOME - q) < 1e-3 * max(1.0, start)


def test_mobile_is_held_until_retract_has_risen_while_the_arm_is_away():
    import numpy as np

    from shared.dynamics.params import TopLevelParams
    from shared.dynamics.toplevel import MOBILE, RETRACT, hold_mobile_until_retract, toplevel_competition

    p = TopLevelParams()
    home = np.zeros(7)
    out = home + 0.8  # the arm out over the table
    far = toplevel_competition(3.0, out, home, p)  # a new far target: Mobile and Retract both to rise
    held = hold_mobile_until_retract(far.alpha, far.gamma, np.array([0.02, 0.9, 0.01]), p)
    assert far.alpha[MOBILE] > 0.9 and held[MOBILE] < 0.0 and held[RETRACT] == far.alpha[RETRACT]
    # Retract established: Eq. 7 holds Mobile by itself, nothing is changed
    assert np.array_equal(hold_mobile_until_retract(far.alpha, far.gamma, np.array([0.02, 0.1, 0.85]), p), far.alpha)
    # the arm at home (the mission's start): Mobile and Retract together, as in the paper
    start = toplevel_competition(3.0, home, home, p)
    assert np.array_equal(hold_mobile_until_retract(start.alpha, start.gamma, np.array([0.02, 0.02, 0.02]), p), start.alpha)
    # near the target (acquiring, Retract's advantage negative): the paper's approach, not held
    near = toplevel_competition(0.4, out, home, p)
    assert np.array_equal(hold_mobile_until_retract(near.alpha, near.gamma, np.array([0.9, 0.9, 0.01]), p), near.alpha)
