"""The dense DAQP backend against the CVXPY oracle: same QP solutions, same short simulations.

Part (b) simulates the first 40 steps (2 s at dt = 0.05 s) of each of the six
paper scenarios once with each backend; the CVXPY runs take about 15-20 s each.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.settings.schema import paper_config, resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import PAPER_PATHS, build_scenario
from problem_factory import random_problem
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
    dense = DenseBackend(fast=fast)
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
            solved = DenseBackend(fast=False).solve(problem)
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


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["single", "dual", "hybrid", "dual-full"]),
    st.lists(st.floats(0.05, 20.0), min_size=4, max_size=4),
    st.sampled_from(["global", "path"]),
    st.floats(-0.8, 0.8),
    st.floats(0.0, 0.05),
)
def test_dense_agrees_with_the_oracle_on_problems_of_random_settings(
    oracle: CvxpyBackend, strategy: str, qf_scale: list[float], frame: str, sy: float, deadband: float
) -> None:
    """The problems a run builds with qf != q, either formation frame, another relaxation and a
    dead-band or none: the dense backend's controls equal the oracle's on the same data."""
    q = (800.0, 600.0, 30.0, 2.0)
    qf = [a * b for a, b in zip(q, qf_scale, strict=True)]
    overrides = [f"weights.q={list(q)}", f"weights.qf={qf}", f'strategy.formation_frame="{frame}"',
                 f"formation.relax_sy={sy}", f"formation.deadband_m={deadband}"]
    sim = Simulation(build_scenario(resolve_settings(strategy, None, overrides), "curved"), duration_s=0.6)
    for controller in sim.controllers:
        controller.keep_problems = True
    sim.run()
    problems = [c.problems[k] for c in sim.controllers for k in (0, len(c.problems) // 2, -1)]
    for problem in problems:
        np.testing.assert_allclose(problem.state_terms.weights[-1, :4], qf)
        expected, got = oracle.solve(problem), DenseBackend(fast=False).solve(problem)
        assert expected.ok and got.ok
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-5)
