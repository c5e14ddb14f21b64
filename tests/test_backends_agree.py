"""The dense DAQP backend against the CVXPY oracle: same QP solutions, same short simulations.

Part (b) simulates the first 40 steps (2 s at dt = 0.05 s) of each of the six
paper scenarios once with each backend; the CVXPY runs take about 15-20 s each.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.settings.schema import paper_config
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import PAPER_PATHS, build_scenario
from problem_factory import dense_backend, random_problem
from test_condense import demanding_problem

PROBLEMS = [(seed, horizon) for seed in range(8) for horizon in (3, 5, 10)]


@pytest.fixture(scope="module")
def oracle() -> CvxpyBackend:
    return CvxpyBackend()


@pytest.mark.parametrize("fast", [False, None], ids=["reference", "default"])
@pytest.mark.parametrize(("seed", "horizon"), PROBLEMS)
def test_random_problems_same_controls(
    oracle: CvxpyBackend, fast: bool | None, seed: int, horizon: int
) -> None:
    dense = dense_backend(fast)
    for problem in (random_problem(np.random.default_rng(seed), horizon), demanding_problem(seed, horizon)):
        expected = oracle.solve(problem)
        got = dense.solve(problem)
        assert expected.ok, expected.status
        assert got.ok, got.status
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-5)


def test_enough_problem_instances() -> None:
    assert len(PROBLEMS) >= 20


@pytest.mark.parametrize("path", PAPER_PATHS)
@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_short_simulations_agree(strategy: str, path: str) -> None:
    scenario = build_scenario(paper_config(strategy), path)
    dense = Simulation(scenario, backend="dense", duration_s=2.0).run()
    oracle = Simulation(scenario, backend="cvxpy", duration_s=2.0).run()
    assert dense.steps == oracle.steps == 40
    assert not dense.fallbacks.any() and not oracle.fallbacks.any()
    np.testing.assert_allclose(dense.inputs, oracle.inputs, rtol=0, atol=1e-5)
    np.testing.assert_allclose(dense.states[..., :2], oracle.states[..., :2], rtol=0, atol=1e-3)
    # the robots did move, so agreement is not trivial
    assert np.min(np.hypot(*(dense.states[-1, :, :2] - dense.states[0, :, :2]).T)) > 0.5


def _cutting_rows(problem, seed: int, l1: float):  # noqa: ANN001, ANN202
    """``problem`` with two soft half-plane rows per stage that cut 2 cm off its unconstrained optimum."""
    from dataclasses import replace

    from formation_mpc.qp.problem import StateInequalities

    free = CvxpyBackend().solve(problem)
    assert free.ok
    x = problem.predict(free.u)[1:]
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-np.pi, np.pi, (problem.horizon, 2))
    rows = np.zeros((problem.horizon, 2, 4))
    rows[:, :, 0], rows[:, :, 1] = np.cos(angles), np.sin(angles)
    upper = np.einsum("kjs,ks->kj", rows, x) - 0.02
    return replace(problem, inequalities=StateInequalities(rows, upper, l1, 1.0))


@pytest.mark.parametrize(("seed", "horizon"), PROBLEMS[::2])
def test_soft_inequality_rows_dense_agrees_with_the_oracle(
    oracle: CvxpyBackend, seed: int, horizon: int
) -> None:
    base = random_problem(np.random.default_rng(seed), horizon)
    problem = _cutting_rows(base, seed, l1=1e3)
    expected, got = oracle.solve(problem), dense_backend().solve(problem)
    assert expected.ok and got.ok, (expected.status, got.status)
    np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-5)
    assert problem.cost(got.u) == pytest.approx(problem.cost(expected.u), rel=1e-7, abs=1e-7)
    # the rows bind: the plan moves away from the unconstrained one
    assert np.max(np.abs(got.u - oracle.solve(base).u)) > 1e-4
    # x_1 does not depend on the inputs, so its rows cannot be met: the slacks take them,
    # and the QP stays feasible
    excess = problem.inequalities.excess(problem.predict(got.u)[1:])
    np.testing.assert_allclose(excess[0], 0.02, atol=1e-9)
