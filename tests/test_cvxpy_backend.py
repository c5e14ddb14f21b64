"""The CVXPY oracle against truths built without any other backend.

The truths come from the problem's own :meth:`MpcProblem.cost` and
:meth:`MpcProblem.predict`: the cost is quadratic in the inputs, so central
finite differences with a unit step give its gradient and Hessian exactly up to
rounding, and the bounds are affine in the inputs, so differences of
``predict`` give them exactly too.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.qp.problem import Bounds, MpcProblem
from problem_factory import random_problem

HORIZONS = (3, 5, 8)
SEEDS = (0, 1, 2, 3)


def quadratic_model(problem: MpcProblem) -> tuple[float, np.ndarray, np.ndarray]:
    """Cost as ``c + g @ z + z @ H @ z / 2`` in the flattened inputs ``z``.

    Central differences about ``z = 0`` with step ``h`` are exact for a
    quadratic, so ``h = 1`` keeps rounding error smallest.
    """
    n = 2 * problem.horizon
    h = 1.0

    def f(z: np.ndarray) -> float:
        return problem.cost(z.reshape(problem.horizon, 2))

    eye = np.eye(n) * h
    zero = np.zeros(n)
    c = f(zero)
    g = np.array([(f(eye[i]) - f(-eye[i])) / (2 * h) for i in range(n)])
    hess = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            hess[i, j] = hess[j, i] = (
                f(eye[i] + eye[j]) - f(eye[i] - eye[j]) - f(-eye[i] + eye[j]) + f(-eye[i] - eye[j])
            ) / (4 * h * h)
    return c, g, hess


def linear_constraints(problem: MpcProblem) -> tuple[np.ndarray, np.ndarray]:
    """Every bound as ``G @ z + e >= 0`` in the flattened inputs ``z``."""
    horizon = problem.horizon
    n = 2 * horizon
    b = problem.bounds

    def speeds(z: np.ndarray) -> np.ndarray:
        return problem.predict(z.reshape(horizon, 2))[1:, 3]

    v0 = speeds(np.zeros(n))
    jac_v = np.column_stack([speeds(e) - v0 for e in np.eye(n)])
    select_a = np.eye(n)[0::2]
    select_w = np.eye(n)[1::2]
    diff_w = select_w - np.vstack([np.zeros(n), select_w[:-1]])
    offset_w = np.zeros(horizon)
    offset_w[0] = -problem.u_prev[1]  # omega_0 - omega_{-1}

    ones = np.ones(horizon)
    g_rows = [-select_a, select_a, -select_w, select_w, jac_v, -jac_v, -diff_w, diff_w]
    e_rows = [
        b.a_max * ones,
        b.a_max * ones,
        b.omega_max * ones,
        b.omega_max * ones,
        v0 - b.v_min,
        b.v_max - v0,
        b.domega_step_max - offset_w,
        b.domega_step_max + offset_w,
    ]
    return np.vstack(g_rows), np.concatenate(e_rows)


def test_quadratic_model_reproduces_cost() -> None:
    problem = random_problem(np.random.default_rng(42), horizon=5)
    c, g, hess = quadratic_model(problem)
    z = np.random.default_rng(7).normal(size=2 * problem.horizon)
    model = c + g @ z + 0.5 * z @ hess @ z
    assert model == pytest.approx(problem.cost(z.reshape(-1, 2)), rel=1e-10)


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("seed", SEEDS)
def test_unconstrained_matches_normal_equations(horizon: int, seed: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon=horizon)
    problem.bounds = Bounds(a_max=1e6, omega_max=1e6, v_min=-1e6, v_max=1e6, domega_step_max=1e6)
    _, g, hess = quadratic_model(problem)
    expected = np.linalg.solve(hess, -g).reshape(horizon, 2)

    solution = CvxpyBackend().solve(problem)

    assert solution.ok, solution.status
    assert solution.status == "optimal"
    assert solution.u.shape == (horizon, 2)
    np.testing.assert_allclose(solution.u, expected, atol=1e-6, rtol=0)
    assert solution.iterations > 0


def demanding_problem(seed: int, horizon: int) -> MpcProblem:
    """A random problem whose targets ask for more than the bounds allow."""
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, horizon=horizon)
    targets = problem.state_terms.targets.copy()
    targets[:, 3] = 8.0  # speed target above v_max
    targets[:, 2] += np.linspace(1.0, 3.0, horizon) * rng.choice([-1.0, 1.0])  # sharp turn
    weights = problem.state_terms.weights.copy()
    weights[:, 2:4] *= 20.0
    problem.state_terms = dataclasses.replace(problem.state_terms, targets=targets, weights=weights)
    return problem


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("seed", SEEDS)
def test_active_bounds_match_slsqp(horizon: int, seed: int) -> None:
    problem = demanding_problem(seed, horizon)
    c, g, hess = quadratic_model(problem)
    g_mat, e_vec = linear_constraints(problem)

    solution = CvxpyBackend().solve(problem)

    assert solution.ok, solution.status
    assert problem.constraint_violation(solution.u) <= 1e-7
    slack = g_mat @ solution.u.ravel() + e_vec
    assert np.min(slack) < 1e-6, "the test should exercise an active bound"

    scale = 1.0 / abs(c)  # SLSQP's ftol is absolute: work with a cost of order one

    def cost(z: np.ndarray) -> float:
        return scale * (c + g @ z + 0.5 * z @ hess @ z)

    reference = minimize(
        cost,
        np.zeros(2 * horizon),
        jac=lambda z: scale * (g + hess @ z),
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda z: g_mat @ z + e_vec, "jac": lambda z: g_mat}],
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    assert reference.success, reference.message
    u_ref = reference.x.reshape(horizon, 2)
    assert problem.constraint_violation(u_ref) <= 1e-7

    cvxpy_cost = problem.cost(solution.u)
    reference_cost = problem.cost(u_ref)
    assert cvxpy_cost == pytest.approx(reference_cost, rel=1e-6)
    assert cvxpy_cost <= reference_cost * (1 + 1e-9)


def test_infeasible_problem_reports_failure() -> None:
    problem = random_problem(np.random.default_rng(5), horizon=5)
    problem.x0 = problem.x0.copy()
    problem.x0[3] = 10.0  # far above v_max ...
    problem.C = problem.C.copy()
    problem.C[:, 3] = 0.0
    problem.bounds = dataclasses.replace(problem.bounds, a_max=1e-3)  # ... and no way down

    solution = CvxpyBackend().solve(problem)

    assert not solution.ok
    assert solution.u is None
    assert solution.status != "optimal"
    assert "infeasible" in solution.status


def test_missing_cvxpy_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cvxpy", None)
    with pytest.raises(ImportError, match=r"formation-mpc\[oracle\]"):
        CvxpyBackend()
