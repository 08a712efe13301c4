"""The whole filter over simulated drives (pure, no network): consistency, recovery, clutter, losing track."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from services.localization.exceptions import SettingsError
from services.localization.lines import map_lines_from_segments
from services.localization.step import (
    LocalizerParams,
    OdomReading,
    ScanReading,
    initial_state,
    localize_step,
)
from shared.scenario import DEFAULT_SCENARIO, load_scenario
from tests.localization.simdrive import SCAN_ANGLES, mover_circles, simulate_drive

SC = load_scenario(DEFAULT_SCENARIO)
LINES = map_lines_from_segments(np.array([[w.start, w.end] for w in SC.walls]))
# Start → past the table's left side → its front → to the box at the far right (paper §V-B).
ROUTE = np.array([[3.0, 3.9], [3.2, 3.0], [4.5, 1.6], [6.5, 1.5]])
PARAMS = LocalizerParams()
INITIAL_STD = np.array([0.2, 0.2, math.radians(5.0)])


def pose_error(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    e = est - truth
    e[2] = math.remainder(e[2], 2 * math.pi)
    return e


def run_filter(steps, state):
    errors, covs, reports = [], [], []
    for s in steps:
        state, rep = localize_step(state, s.odom, s.scan, LINES, PARAMS)
        errors.append(pose_error(state.mean, s.truth))
        covs.append(state.cov)
        reports.append(rep)
    return state, np.array(errors), np.array(covs), reports


def test_nees_within_chi_square_bounds_over_a_drive():
    # N Monte Carlo drives, initial pose drawn from the initial covariance. The NEES averaged
    # over the runs follows chi2(3N)/N at each step; its 95 % band must hold the steps.
    n_runs, n_steps = 8, 200
    nees = np.zeros((n_runs, n_steps))
    std = np.array([0.05, 0.05, math.radians(2.0)])
    for run in range(n_runs):
        rng = np.random.default_rng(100 + run)
        steps = simulate_drive(SC.robot.start, ROUTE, SC.segments(), SC.circles(), rng, n_steps)
        state = initial_state(SC.robot.start + rng.normal(size=3) * std, std)
        state.last_dist = np.zeros(2)
        _, err, cov, _ = run_filter(steps, state)
        nees[run] = np.einsum("ki,kij,kj->k", err, np.linalg.inv(cov), err)
    avg = nees.mean(axis=0)
    lo, hi = chi2.ppf(0.025, 3 * n_runs) / n_runs, chi2.ppf(0.975, 3 * n_runs) / n_runs
    inside = np.mean((avg > lo) & (avg < hi))
    assert inside >= 0.85, f"only {inside:.0%} of steps inside [{lo:.2f}, {hi:.2f}], mean NEES {avg.mean():.2f}"
    assert lo < avg.mean() < hi


@pytest.mark.parametrize("offset", [(0.2, 0.0, 5.0), (0.0, -0.2, -5.0), (-0.14, 0.14, 5.0)])
def test_recovers_from_20cm_5deg_initial_error(offset):
    rng = np.random.default_rng(7)
    steps = simulate_drive(SC.robot.start, ROUTE, SC.segments(), SC.circles(), rng, 40)
    wrong = SC.robot.start + np.array([offset[0], offset[1], math.radians(offset[2])])
    state = initial_state(wrong, INITIAL_STD)
    state.last_dist = np.zeros(2)
    _, err, _, reports = run_filter(steps, state)
    pos = np.hypot(err[:, 0], err[:, 1])
    # within a few scans: 2 cm and 0.5° by the fifth scan, and it stays there
    assert np.all(pos[4:] < 0.02), pos[:8]
    assert np.all(np.abs(err[4:, 2]) < math.radians(0.5))
    assert all(r.tracking for r in reports[4:])


def test_movers_and_obstacles_do_not_disturb_the_estimate():
    # Two people walking along the route and near the walls, on top of the table and box.
    rng = np.random.default_rng(21)
    movers_wp = [(np.array([2.3, 0.6]), np.array([2.3, 5.4])), (np.array([7.6, 0.5]), np.array([7.6, 5.5]))]

    def movers(t):
        return mover_circles(movers_wp, [0.5, 0.4], 0.25, t)

    steps = simulate_drive(SC.robot.start, ROUTE, SC.segments(), SC.circles(), rng, 300, movers=movers)
    state = initial_state(SC.robot.start, np.array([0.02, 0.02, math.radians(1.0)]))
    state.last_dist = np.zeros(2)
    _, err, _, reports = run_filter(steps, state)
    pos = np.hypot(err[:, 0], err[:, 1])
    assert pos.max() < 0.05
    assert math.sqrt(np.mean(pos**2)) < 0.02
    assert math.degrees(math.sqrt(np.mean(err[:, 2] ** 2))) < 1.0
    assert np.mean([r.lines_matched for r in reports]) >= 2.0


def test_losing_and_regaining_track():
    rng = np.random.default_rng(4)
    steps = simulate_drive(SC.robot.start, ROUTE, SC.segments(), SC.circles(), rng, 60)
    state = initial_state(SC.robot.start, np.array([0.02, 0.02, math.radians(1.0)]))
    state.last_dist = np.zeros(2)
    blind = ScanReading(np.full(SCAN_ANGLES.size, 8.0), float(SCAN_ANGLES[0]), float(SCAN_ANGLES[1] - SCAN_ANGLES[0]), 8.0)
    tracking = []
    for k, s in enumerate(steps):
        scan = blind if 10 <= k < 10 + PARAMS.lost_after_scans + 5 else s.scan
        state, rep = localize_step(state, s.odom, scan, LINES, PARAMS)
        tracking.append(rep.tracking)
        if 10 <= k < 10 + PARAMS.lost_after_scans + 5:
            assert rep.lines_matched == 0
    lost_at = 10 + PARAMS.lost_after_scans - 1
    assert all(tracking[:lost_at]) and not any(tracking[lost_at : lost_at + 5])
    assert all(tracking[lost_at + 6 :])  # the first good scan brings it back


def test_growing_covariance_means_lost():
    state = initial_state(np.array([4.0, 3.0, 0.0]), np.array([0.6, 0.6, 0.1]))
    state, rep = localize_step(state, None, None, LINES, PARAMS)
    assert not rep.tracking and rep.odom_status == "missing"


def test_odometry_anomalies_are_counted():
    state = initial_state(np.array([1.0, 3.0, 0.0]), np.array([0.02, 0.02, 0.01]))
    half = 2.0**32 / 33215.0 / 2.0
    readings = [(half - 0.01, 1.0), (-half + 0.02, 1.03), (0.001, 0.002), (5.0, 0.01)]
    statuses = []
    for dl, dr in readings:
        state, rep = localize_step(state, OdomReading(np.array([dl, dr]), np.array([0.6, 0.6]), 0.05), None, LINES, PARAMS)
        statuses.append(rep.odom_status)
    assert statuses == ["first", "wrap", "reset", "jump"]
    assert state.counters == {"odom_wrap": 1, "odom_reset": 1, "odom_jump": 1}
    assert abs(state.mean[0] - (1.0 + 0.03 + 0.0015 + 0.03)) < 1e-6  # unequal wheels turn a little


def test_initial_state_validation():
    with pytest.raises(SettingsError):
        initial_state(np.array([1.0, 2.0]), INITIAL_STD)
    with pytest.raises(SettingsError):
        initial_state(np.array([1.0, 2.0, 0.0]), np.array([0.1, 0.0, 0.1]))


def test_a_scan_from_somewhere_else_does_not_pull_the_estimate():
    # A confident filter receives one scan taken 0.5 m and 10° away (a glitch, a wrong
    # frame): the gates must reject it rather than jump.
    rng = np.random.default_rng(8)
    steps = simulate_drive(SC.robot.start, ROUTE, SC.segments(), SC.circles(), rng, 30)
    state = initial_state(SC.robot.start, np.array([0.02, 0.02, math.radians(1.0)]))
    state.last_dist = np.zeros(2)
    state, _, _, _ = run_filter(steps[:20], state)
    before = state.mean.copy()
    from tests.localization.simdrive import noisy_scan

    elsewhere = steps[20].truth + np.array([0.5, -0.3, math.radians(10.0)])
    glitch = noisy_scan(elsewhere, SC.segments(), SC.circles(), rng)
    state, rep = localize_step(state, steps[20].odom, glitch, LINES, PARAMS)
    assert rep.lines_matched == 0
    assert np.linalg.norm(pose_error(state.mean, steps[20].truth)[:2]) < 0.02
    assert np.linalg.norm(state.mean[:2] - before[:2]) < 0.05  # moved by odometry only
