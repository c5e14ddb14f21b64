"""The compiled fast path against the readable reference path (agreement only, no timing).

The reference is :func:`condense`, :func:`rollout`, :func:`linearize` and
``DenseBackend(fast=False)``; the fast path is the kernels of
:mod:`formation_mpc.core.condense_kernels` and :mod:`formation_mpc.core.model_kernels`,
the reused DAQP workspace, and the controller following the backend's path.
Each kernel is also run uncompiled (``py_func``), the fallback when numba is
missing.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.controller import CompiledNumerics, ReferenceNumerics, RobotController
from formation_mpc.core import model_kernels as kernels
from formation_mpc.core.condense_kernels import condense_into
from formation_mpc.qp.condense import DenseWorkspace, condense, condense_fast
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.model import linearize, rollout
from formation_mpc.world.scenarios import PAPER_PATHS, build_scenario
from problem_factory import random_problem

HORIZONS = (1, 2, 3, 5, 8, 20)
SEEDS = range(8)
QP_FIELDS = ("H", "f", "lower", "upper", "A_g", "lower_g", "upper_g")


def _interpreted(function):  # noqa: ANN001, ANN202 - a numba dispatcher or a plain function
    return getattr(function, "py_func", function)


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("seed", SEEDS)
def test_condense_fast_equals_condense(horizon: int, seed: int) -> None:
    problem = random_problem(np.random.default_rng(seed), horizon)
    reference = condense(problem)
    fast = condense_fast(problem)
    for name in QP_FIELDS:
        np.testing.assert_allclose(getattr(fast, name), getattr(reference, name), rtol=1e-10, atol=1e-10)
    assert fast.constant == pytest.approx(reference.constant, rel=1e-10, abs=1e-10)


def test_condense_fast_reuses_and_overwrites_its_workspace() -> None:
    rng = np.random.default_rng(42)
    workspace = DenseWorkspace.for_horizon(5)
    for _ in range(5):
        problem = random_problem(rng, 5)
        fast = condense_fast(problem, workspace)
        assert fast.H is workspace.H
        np.testing.assert_allclose(fast.H, condense(problem).H, rtol=1e-10, atol=1e-10)
    other = condense_fast(random_problem(rng, 3), workspace)  # another horizon: fresh buffers
    assert other.H.shape == (6, 6)


def test_condense_kernel_uncompiled_equals_condense() -> None:
    problem = random_problem(np.random.default_rng(7), 4)
    ws = DenseWorkspace.for_horizon(4)
    st, b = problem.state_terms, problem.bounds
    constant = _interpreted(condense_into)(
        problem.A, problem.B, problem.C, problem.x0, st.rows, st.targets, st.weights,
        problem.r, problem.rd, problem.u_prev,
        b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
        ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
    )
    reference = condense(problem)
    np.testing.assert_allclose(ws.H, reference.H, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ws.f, reference.f, rtol=1e-10, atol=1e-10)
    assert constant == pytest.approx(reference.constant, rel=1e-10)


@pytest.mark.parametrize("compiled", [True, False])
def test_rollout_and_linearize_kernels_equal_the_model(compiled: bool) -> None:
    rng = np.random.default_rng(3)
    rollout_into = kernels.rollout_into if compiled else _interpreted(kernels.rollout_into)
    linearize_into = kernels.linearize_into if compiled else _interpreted(kernels.linearize_into)
    for horizon in HORIZONS:
        x0 = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-4, 4), rng.uniform(0, 3)])
        u = rng.uniform(-2, 2, (horizon, 2))
        states = np.empty((horizon + 1, 4))
        rollout_into(x0, u, 0.05, states)
        np.testing.assert_allclose(states, rollout(x0, u, 0.05), rtol=1e-12, atol=1e-12)
        A, C = np.empty((horizon, 4, 4)), np.empty((horizon, 4))
        linearize_into(states, 0.05, A, C)
        A_ref, B_ref, C_ref = linearize(states[:-1], u, 0.05)
        np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(C, C_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(kernels.input_jacobian(horizon, 0.05), B_ref)


def test_compiled_numerics_equal_reference_numerics() -> None:
    rng = np.random.default_rng(5)
    fast, reference = CompiledNumerics(), ReferenceNumerics()
    x0 = np.array([1.0, -2.0, 0.3, 1.5])
    u, u_other = rng.uniform(-1, 1, (5, 2)), rng.uniform(-1, 1, (5, 2))
    np.testing.assert_allclose(fast.rollout(x0, u, 0.05), reference.rollout(x0, u, 0.05), atol=1e-12)
    states = reference.rollout(x0, u, 0.05)
    pairs = zip(fast.linearize(states[:-1], u, 0.05), reference.linearize(states[:-1], u, 0.05), strict=True)
    for a, b in pairs:
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert fast.change(u, u_other) == pytest.approx(reference.change(u, u_other), rel=1e-12)


def test_copy_checked_reports_non_finite_entries() -> None:
    out = np.empty((2, 2))
    assert kernels.copy_checked(np.arange(4.0), out)
    np.testing.assert_array_equal(out, [[0.0, 1.0], [2.0, 3.0]])
    assert not kernels.copy_checked(np.array([0.0, np.nan, 1.0, 2.0]), out)
    assert not kernels.copy_checked(np.array([0.0, 1.0, np.inf, 2.0]), out)


@pytest.mark.parametrize("horizon", (3, 5, 10))
def test_fast_backend_solves_like_the_reference_backend(horizon: int) -> None:
    rng = np.random.default_rng(11)
    fast, reference, cold = DenseBackend(fast=True), DenseBackend(fast=False), DenseBackend(warm_start=False)
    for _ in range(20):
        problem = random_problem(rng, horizon)
        a, b, c = fast.solve(problem), reference.solve(problem), cold.solve(problem)
        assert a.ok and b.ok and c.ok
        np.testing.assert_allclose(a.u, b.u, atol=1e-9)
        np.testing.assert_allclose(c.u, b.u, atol=1e-9)


def test_fast_backend_reports_an_infeasible_problem_and_recovers() -> None:
    rng = np.random.default_rng(2)
    backend = DenseBackend(fast=True)
    problem = random_problem(rng, 5)
    problem.bounds.v_min = 10.0  # above v_max: no input sequence satisfies the speed window
    failed = backend.solve(problem)
    assert not failed.ok and failed.u is None
    good = random_problem(rng, 5)
    np.testing.assert_allclose(backend.solve(good).u, DenseBackend(fast=False).solve(good).u, atol=1e-9)


def test_controller_follows_the_backend_path_and_keeps_problems_on_request() -> None:
    settings = resolve_settings("dual", None, [])
    assert RobotController(settings, DenseBackend(fast=True)).fast
    assert not RobotController(settings, DenseBackend(fast=False)).fast
    assert RobotController(settings, DenseBackend(fast=False), fast=True).fast
    scenario = build_scenario(settings, "curved")
    sim = Simulation(scenario, duration_s=0.5)
    for controller in sim.controllers:
        controller.keep_problems = True
    log = sim.run()
    kept = sum(len(c.problems) for c in sim.controllers)
    assert kept == int(np.sum(log.iterations)) > 0


@pytest.mark.parametrize("strategy", ["single", "dual"])
@pytest.mark.parametrize("path", PAPER_PATHS)
def test_fast_simulation_equals_reference_simulation(strategy: str, path: str) -> None:
    scenario = build_scenario(resolve_settings(strategy, None, []), path)
    n = scenario.formation.size
    fast = Simulation(scenario, backends=[DenseBackend(fast=True) for _ in range(n)]).run()
    reference = Simulation(scenario, backends=[DenseBackend(fast=False) for _ in range(n)]).run()
    assert fast.outcome == reference.outcome
    assert fast.steps == reference.steps
    np.testing.assert_allclose(fast.inputs, reference.inputs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.states, reference.states, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.iterations, reference.iterations)


def test_fast_backend_without_daqp_model_solves_afresh() -> None:
    import types

    import daqp

    rng = np.random.default_rng(13)
    backend = DenseBackend(fast=True)
    backend._daqp = types.SimpleNamespace(solve=daqp.solve)  # a daqp from before daqp.Model
    reference = DenseBackend(fast=False)
    for _ in range(5):
        problem = random_problem(rng, 5)
        np.testing.assert_allclose(backend.solve(problem).u, reference.solve(problem).u, atol=1e-9)
