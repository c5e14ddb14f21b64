"""The dense DAQP backend against the CVXPY oracle: same QP solutions, same short simulations.

Part (b) simulates the first 40 steps (2 s at dt = 0.05 s) of each of the six
paper scenarios once with each backend; the CVXPY runs take about 15-20 s each.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.settings.schema import paper_config
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import PAPER_PATHS, build_scenario
from problem_factory import dense_backend, random_problem
from test_condense import demanding_problem
from test_cvxpy_backend import quadratic_model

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


def test_the_oracle_problems_exercise_the_bounds() -> None:
    """The agreement above means something only if the bounds bind: in at least a third of the
    problems the unconstrained optimum breaks a bound, and the constrained solution does not."""
    binding = 0
    for seed, horizon in PROBLEMS:
        rng = np.random.default_rng(seed)
        for problem in (random_problem(rng, horizon), demanding_problem(seed, horizon)):
            _, g, hess = quadratic_model(problem)
            free = np.linalg.solve(hess, -g).reshape(horizon, 2)
            solved = DenseBackend().solve(problem)
            assert solved.ok
            assert problem.constraint_violation(solved.u) <= 1e-6
            binding += int(problem.constraint_violation(free) > 1e-3)
    assert binding >= 2 * len(PROBLEMS) / 3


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


