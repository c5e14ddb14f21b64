"""Condensing and the dense DAQP backend against the problem's own cost, predictions and KKT.

Truths come from :class:`MpcProblem` itself (``cost``, ``predict`` and
``constraint_violation`` evaluate the problem term by term, without
condensing) and from the first-order optimality conditions.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import nnls

from formation_mpc.qp.condense import condense, state_map
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.problem import Bounds, MpcProblem
from problem_factory import dense_backend, random_problem

SEEDS = range(8)
HORIZONS = (1, 3, 5, 10)


def demanding_problem(seed: int, horizon: int) -> MpcProblem:
    """A random problem whose speed and turn targets ask for more than the bounds allow."""
    rng = np.random.default_rng(1000 + seed)
    problem = random_problem(rng, horizon=horizon)
    targets = problem.state_terms.targets.copy()
    targets[:, 3] = 8.0
    targets[:, 2] += np.linspace(1.0, 3.0, horizon) * rng.choice([-1.0, 1.0])
    weights = problem.state_terms.weights.copy()
    weights[:, 2:4] *= 20.0
    problem.state_terms = dataclasses.replace(problem.state_terms, targets=targets, weights=weights)
    return problem


def condensed_violation(qp, z: np.ndarray) -> float:
    """Largest violation of the condensed QP's bounds by flattened inputs ``z``."""
    g = qp.A_g @ z
    parts = [z - qp.upper, qp.lower - z, g - qp.upper_g, qp.lower_g - g]
    return float(max(0.0, max(float(np.max(p)) for p in parts)))


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("seed", SEEDS)
def test_condensed_cost_equals_problem_cost(seed: int, horizon: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon=horizon)
    qp = condense(problem)
    n_u = 2 * horizon
    assert qp.H.shape == (n_u, n_u) and qp.f.shape == (n_u,)
    np.testing.assert_allclose(qp.H, qp.H.T, rtol=0, atol=1e-9 * np.abs(qp.H).max())
    rng = np.random.default_rng(seed + 50)
    for scale in (0.0, 0.1, 1.0, 5.0):
        z = scale * rng.normal(size=n_u)
        condensed = 0.5 * z @ qp.H @ z + qp.f @ z + qp.constant
        assert condensed == pytest.approx(problem.cost(z.reshape(horizon, 2)), rel=1e-8)


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("seed", SEEDS)
def test_state_map_and_speed_rows_reproduce_predictions(seed: int, horizon: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon=horizon)
    qp = condense(problem)
    G, h = state_map(problem)
    b = problem.bounds
    rng = np.random.default_rng(seed + 60)
    for _ in range(3):
        z = rng.normal(size=2 * horizon)
        predicted = problem.predict(z.reshape(horizon, 2))[1:]
        np.testing.assert_allclose(np.einsum("kjn,n->kj", G, z) + h, predicted, rtol=0, atol=1e-10)
        # speed rows: lower_g = v_min - h_v and upper_g = v_max - h_v, so A_v z + h_v = v
        speed_offset = b.v_min - qp.lower_g[:horizon]
        np.testing.assert_allclose(b.v_max - qp.upper_g[:horizon], speed_offset, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qp.A_g[:horizon] @ z + speed_offset, predicted[:, 3], rtol=0, atol=1e-10)
        # yaw-rate change rows: omega_k - omega_{k-1} against u_prev at k = 0
        omega = np.concatenate([[problem.u_prev[1]], z[1::2]])
        yaw_offset = qp.upper_g[horizon:] - b.domega_step_max
        np.testing.assert_allclose(qp.A_g[horizon:] @ z - yaw_offset, np.diff(omega), rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", SEEDS)
def test_condensed_bounds_are_the_problem_bounds(seed: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon=6)
    qp = condense(problem)
    rng = np.random.default_rng(seed + 70)
    for scale in (0.05, 0.5, 3.0):
        z = scale * rng.normal(size=12)
        assert condensed_violation(qp, z) == pytest.approx(
            problem.constraint_violation(z.reshape(6, 2)), abs=1e-10
        )


def kkt_residual(problem: MpcProblem, u: np.ndarray, active_tol: float = 1e-7) -> float:
    """Relative stationarity residual with non-negative multipliers on the active bounds.

    Stationarity at a minimum of ``0.5 z'Hz + f'z`` under ``lower <= C z <= upper``:
    ``H z + f + sum_i mu_i n_i = 0`` with ``mu_i >= 0`` and ``n_i`` the outward normal
    of each active bound (``+c_i`` at an upper bound, ``-c_i`` at a lower one). The
    multipliers come from non-negative least squares, so a wrong sign cannot help.
    """
    qp = condense(problem)
    z = u.ravel()
    gradient = qp.H @ z + qp.f
    rows = np.vstack([np.eye(z.size), qp.A_g])
    values = rows @ z
    upper = np.concatenate([qp.upper, qp.upper_g])
    lower = np.concatenate([qp.lower, qp.lower_g])
    normals = [rows[i] for i in np.flatnonzero(values >= upper - active_tol)]
    normals += [-rows[i] for i in np.flatnonzero(values <= lower + active_tol)]
    scale = np.linalg.norm(qp.f) + np.linalg.norm(qp.H, 2) * np.linalg.norm(z) + 1.0
    if not normals:
        return float(np.linalg.norm(gradient) / scale)
    _, residual = nnls(np.column_stack(normals), -gradient)
    return float(residual / scale)


@pytest.fixture(params=[False, None], ids=["reference", "default"])
def backend(request: pytest.FixtureRequest) -> DenseBackend:
    """The readable reference path and the default path (compiled when numba is there)."""
    return dense_backend(request.param)


@pytest.mark.parametrize("horizon", (3, 5, 8))
@pytest.mark.parametrize("seed", SEEDS)
def test_dense_solution_is_feasible_and_optimal(backend: DenseBackend, seed: int, horizon: int) -> None:
    for problem in (random_problem(np.random.default_rng(seed), horizon), demanding_problem(seed, horizon)):
        solution = backend.solve(problem)
        assert solution.ok, solution.status
        assert solution.u.shape == (horizon, 2)
        assert problem.constraint_violation(solution.u) <= 1e-7
        assert kkt_residual(problem, solution.u) <= 1e-8


def test_demanding_problems_exercise_active_bounds() -> None:
    active = 0
    for seed in SEEDS:
        problem = demanding_problem(seed, 5)
        solution = dense_backend(False).solve(problem)
        qp = condense(problem)
        z = solution.u.ravel()
        g = qp.A_g @ z
        slack = np.concatenate([qp.upper - z, z - qp.lower, qp.upper_g - g, g - qp.lower_g])
        active += int(np.min(slack) < 1e-7)
    assert active == len(SEEDS)


def test_kkt_check_rejects_a_suboptimal_point() -> None:
    problem = demanding_problem(0, 5)
    u = dense_backend(False).solve(problem).u
    nudged = u.copy()
    nudged[2, 0] += 1e-3 if nudged[2, 0] < 0 else -1e-3
    assert problem.cost(nudged) > problem.cost(u)
    assert kkt_residual(problem, nudged) > 1e-6


@pytest.mark.parametrize("seed", SEEDS)
def test_unconstrained_solution_solves_the_normal_equations(backend: DenseBackend, seed: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon=5)
    problem.bounds = Bounds(a_max=1e6, omega_max=1e6, v_min=-1e6, v_max=1e6, domega_step_max=1e6)
    qp = condense(problem)
    expected = np.linalg.solve(qp.H, -qp.f)
    solution = backend.solve(problem)
    assert solution.ok, solution.status
    np.testing.assert_allclose(solution.u.ravel(), expected, rtol=0, atol=1e-9)


def test_infeasible_problem_is_reported_not_raised(backend: DenseBackend) -> None:
    problem = random_problem(np.random.default_rng(5), horizon=5)
    problem.x0 = problem.x0.copy()
    problem.x0[3] = 10.0  # far above v_max, and no way down with a_max = 1e-3
    problem.C = np.zeros_like(problem.C)
    problem.bounds = dataclasses.replace(problem.bounds, a_max=1e-3)
    solution = backend.solve(problem)
    assert not solution.ok
    assert solution.u is None
    assert solution.status != "optimal"
