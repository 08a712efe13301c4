"""The fast box-QP path and Clarabel's API agree with the cvxpy reference; limits hold."""

import numpy as np
import pytest

from shared.ik import (
    IKInputError,
    IKParams,
    IKProblem,
    IKSolveError,
    build_ik,
    nullspace_projector,
    objective,
    solve_ik,
    solve_ik_box,
    solve_ik_clarabel,
    solve_ik_cvxpy,
    solve_problem,
)
from shared.kinematics import JOINT_LIMITS, VELOCITY_LIMITS, jacobian

PARAMS = IKParams()
H_PERIOD = 0.05


def _random_instances(seed: int, n: int, kind: str):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        if kind == "random":
            q = rng.uniform(-0.9, 0.9, 7) * JOINT_LIMITS
        elif kind == "singular":
            # Stretched arm (joints 2, 4, 6 near zero) and wrist alignments.
            q = rng.uniform(-1.0, 1.0, 7)
            q[[1, 3, 5]] = rng.normal(0.0, 1e-3, 3)
        else:  # at the position limits
            q = rng.choice([-1.0, 1.0], 7) * (PARAMS.joint_limits - rng.uniform(0.0, 0.01, 7))
        qd = rng.uniform(-1.0, 1.0, 7) * VELOCITY_LIMITS * rng.choice([0.0, 0.3, 1.0])
        xdot = rng.normal(size=6) * rng.choice([0.01, 0.3, 3.0])
        yield build_ik(q, qd, jacobian(q), xdot, H_PERIOD, PARAMS)


@pytest.mark.parametrize("kind", ["random", "singular", "at_limits"])
def test_fast_paths_agree_with_cvxpy(kind):
    for problem in _random_instances({"random": 1, "singular": 2, "at_limits": 3}[kind], 40, kind):
        reference = solve_ik_cvxpy(problem)
        for fast in (solve_ik_box, solve_ik_clarabel):
            qd = fast(problem)
            np.testing.assert_allclose(qd, reference, atol=1e-6)
            assert np.all(qd >= problem.lower) and np.all(qd <= problem.upper)
            assert objective(problem, qd) <= objective(problem, reference) + 1e-9


def test_box_solution_is_optimal_against_perturbations():
    # No feasible nudge lowers the cost: a check independent of any other solver.
    rng = np.random.default_rng(5)
    for problem in _random_instances(11, 20, "at_limits"):
        qd = solve_ik_box(problem)
        best = objective(problem, qd)
        for _ in range(50):
            trial = np.clip(qd + rng.normal(0.0, 1e-3, 7), problem.lower, problem.upper)
            assert objective(problem, trial) >= best - 1e-12


def test_unconstrained_solution_tracks_the_screw():
    q = np.array([0.1, 0.6, -0.2, -1.4, 0.3, 0.8, 0.0])
    xdot = np.array([0.01, -0.005, 0.008, 0.0, 0.01, 0.0])
    qd = solve_ik(q, np.zeros(7), jacobian(q), xdot, H_PERIOD, PARAMS)
    # Only the small damping (1e-4) shrinks the answer, by well under 1 %.
    np.testing.assert_allclose(jacobian(q) @ qd, xdot, rtol=0.01, atol=1e-5)


def test_singular_configuration_gives_bounded_velocities():
    q = np.zeros(7)  # fully stretched: the tool cannot move along z
    xdot = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    problem = build_ik(q, np.zeros(7), jacobian(q), xdot, H_PERIOD, PARAMS)
    qd = solve_problem(problem)
    assert np.all(qd <= problem.upper + 1e-12) and np.all(qd >= problem.lower - 1e-12)
    assert np.all(np.abs(qd) < 1e-6)  # nothing in the row space of J helps


def test_hessian_and_box_are_inspectable():
    q = np.array([0.5, 0.6, 0.7, -1.2, 0.3, 0.8, 0.4])
    problem = build_ik(q, np.zeros(7), jacobian(q), np.zeros(6), H_PERIOD, PARAMS)
    assert isinstance(problem, IKProblem)
    np.testing.assert_allclose(problem.H, problem.H.T)
    assert np.all(np.linalg.eigvalsh(problem.H) >= PARAMS.damping * (1 - 1e-9))
    # Posture term pulls toward the middle of the range (zero), in the null space of J only.
    assert np.linalg.norm(problem.c) > 1e-4
    np.testing.assert_allclose(jacobian(q) @ problem.c, 0.0, atol=1e-8)
    n = nullspace_projector(jacobian(q))
    np.testing.assert_allclose(problem.c, PARAMS.posture_weight * PARAMS.posture_gain * n @ q)


@pytest.mark.parametrize("backend", [solve_ik_box, solve_ik_clarabel, solve_ik_cvxpy])
def test_empty_box_raises_a_named_error(backend):
    problem = IKProblem(np.eye(7), np.zeros(7), np.ones(7), np.zeros(7))
    with pytest.raises(IKSolveError) as info:
        backend(problem)
    assert info.value.problem is problem


def test_singular_hessian_raises_in_the_fast_path():
    problem = IKProblem(np.zeros((7, 7)), np.ones(7), -np.ones(7), np.ones(7))
    with pytest.raises(IKSolveError, match="singular"):
        solve_ik_box(problem)


@pytest.mark.parametrize(
    "args",
    [
        (np.zeros(6), np.zeros(7), np.zeros((6, 7)), np.zeros(6), 0.05),
        (np.zeros(7), np.zeros(7), np.zeros((6, 7)), np.full(6, np.nan), 0.05),
        (np.zeros(7), np.zeros(7), np.zeros((6, 7)), np.zeros(6), 0.0),
    ],
)
def test_bad_inputs_raise_a_named_error(args):
    with pytest.raises(IKInputError):
        build_ik(*args, PARAMS)


def test_unknown_solver_and_bad_params_are_refused():
    problem = build_ik(np.zeros(7), np.zeros(7), jacobian(np.zeros(7)), np.zeros(6), 0.05, PARAMS)
    with pytest.raises(IKInputError, match="unknown IK solver"):
        solve_problem(problem, "osqp")
    with pytest.raises(IKInputError, match="damping"):
        IKParams(damping=0.0)


def test_point_task_moves_the_elbow_the_asked_way():
    from shared.ik import PointTask
    from shared.kinematics import joint_frames, point_jacobian

    q = np.array([0.0, 0.6, 0.0, -1.6, 0.0, 0.9, 0.0])
    frames = joint_frames(q)
    Je = point_jacobian(frames, 3, frames[3, :3, 3])
    push = np.array([0.0, 0.05, 0.0])  # elbow sideways, tool held still
    problem = build_ik(q, np.zeros(7), jacobian(q), np.zeros(6), H_PERIOD, PARAMS, [PointTask(Je, push, 0.5)])
    qd = solve_problem(problem)
    elbow_v = Je @ qd
    assert elbow_v @ push > 0.5 * push @ push  # mostly does what the point task asks
    assert np.linalg.norm(jacobian(q) @ qd) < 0.1 * np.linalg.norm(elbow_v)  # in the tool's null space


def test_indefinite_hessian_is_refused_by_the_fast_path():
    H = np.diag([1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
    problem = IKProblem(H, np.ones(7), -np.ones(7), np.ones(7))
    with pytest.raises(IKSolveError, match="positive definite"):
        solve_ik_box(problem)
