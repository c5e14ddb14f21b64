"""The two paths of the compiled condensing (``core/condense_kernels.py``) against each other.

:func:`condense_qp` takes :func:`_condense_unicycle` when the dynamics have the
unicycle's sparsity (:func:`is_unicycle`) and the generic loops of
:func:`_condense_general` otherwise. The unicycle's path relies on that
structure, so: the structure holds for what the controller's linearizations
write (the compiled ``linearize_into`` and the readable ``linearize`` of a
real run's logged problems), any entry off the structure sends a problem to
the generic path, and on unicycle problems both paths write the same QP value
for value (random problems with and without inequality rows and dead-bands,
and the problems a real run solves).
"""

from __future__ import annotations

from dataclasses import replace
from itertools import product

import numpy as np
import pytest

from formation_mpc.core import condense_kernels as ck
from formation_mpc.core.model_kernels import input_jacobian, linearize_into, rollout_into
from formation_mpc.qp.condense import (
    DenseWorkspace,
    condense,
    condense_fast,
    kernel_dynamics,
    kernel_params,
    kernel_terms,
)
from formation_mpc.qp.problem import StateInequalities
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from problem_factory import random_problem
from test_deadband import with_random_deadband

QP_FIELDS = ("H", "f", "lower", "upper", "A_g", "lower_g", "upper_g")
OFF_STRUCTURE_A = [(i, j) for i, j in product(range(4), range(4)) if not (i < 2 and j >= 2)]
OFF_STRUCTURE_B = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (3, 1)]


def _with_rows(problem, rng: np.random.Generator, c: int = 2):  # noqa: ANN001, ANN202
    """``problem`` with ``c`` random soft inequality rows per stage, one of them absent."""
    T = problem.horizon
    rows = rng.normal(size=(T, c, 4))
    upper = rng.normal(size=(T, c)) + rows[:, :, :2] @ problem.x0[:2]
    upper[0, 0] = ck.NO_BOUND
    return replace(problem, inequalities=StateInequalities(rows, upper, 50.0, 0.5))


def _both_paths(problem) -> tuple[tuple, tuple]:  # noqa: ANN001
    """What the unicycle's path and the generic path write for ``problem`` (buffers NaN-filled first)."""
    terms = kernel_terms(problem)
    dyn, params = kernel_dynamics(problem), kernel_params(problem)
    out = []
    for path in (ck._condense_unicycle, ck._condense_general):
        ws = DenseWorkspace.for_sizes(problem.horizon, terms[1].shape[1], terms[5].shape[1])
        for buffer in (ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower, ws.stages, ws.work):
            buffer[...] = np.nan
        n_z = ck._count_deadband(terms[2], terms[3], ws.slack_rows)
        n_s = ck.count_inequalities(terms[5])
        n_u = 2 * problem.horizon
        n, m_g = n_u + n_z + n_s, n_u + n_s
        constant = path(dyn, terms, params, ws.buffers(), (n_z, n_s, n, m_g))
        slack_bounds = np.r_[n_u : n_u + n_z]  # written by condense_qp after either path
        ws.upper[slack_bounds] = ws.lower[slack_bounds] = 0.0
        out.append((n, m_g, constant, ws.H[: n * n].copy(), ws.f[:n].copy(), ws.A_g[: m_g * n].copy(),
                    ws.upper[: n + m_g].copy(), ws.lower[: n + m_g].copy()))
    return out[0], out[1]


def _assert_same_values(a: tuple, b: tuple) -> None:
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)  # equal values (a zero's sign aside); no NaN: every entry written


def test_the_linearizations_have_the_unicycle_structure() -> None:
    rng = np.random.default_rng(5)
    for horizon in (1, 5, 20):
        x0 = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-4, 4), rng.uniform(0, 3)])
        states, A, C = np.empty((horizon + 1, 4)), np.empty((horizon, 4, 4)), np.empty((horizon, 4))
        rollout_into(x0, rng.uniform(-2, 2, (horizon, 2)), 0.05, states)
        linearize_into(states, 0.05, A, C)
        assert ck.is_unicycle(A, np.array(input_jacobian(horizon, 0.05)))
        problem = random_problem(rng, horizon)
        assert ck.is_unicycle(problem.A, problem.B)
    still = np.zeros((3, 4))  # standing still, heading 0: the speed entries are exactly zero
    A, C = np.empty((2, 4, 4)), np.empty((2, 4))
    linearize_into(still, 0.05, A, C)
    assert ck.is_unicycle(A, np.array(input_jacobian(2, 0.05)))


def test_any_entry_off_the_structure_takes_the_generic_path() -> None:
    problem = random_problem(np.random.default_rng(6), 4)
    assert ck.is_unicycle(problem.A, problem.B)
    for (i, j), k in product(OFF_STRUCTURE_A, (0, 3)):
        A = problem.A.copy()
        A[k, i, j] += 0.01
        assert not ck.is_unicycle(A, problem.B), (i, j, k)
    for (i, j), k in product(OFF_STRUCTURE_B, (0, 3)):
        B = problem.B.copy()
        B[k, i, j] = 0.01
        assert not ck.is_unicycle(problem.A, B), (i, j, k)
    A = problem.A.copy()
    A[2, 0, 2] = np.nan
    assert ck.is_unicycle(A, problem.B)  # an entry the structure leaves free
    A[2, 2, 2] = np.nan
    assert not ck.is_unicycle(A, problem.B)


@pytest.mark.parametrize("horizon", (1, 2, 5, 20))
def test_generic_dynamics_condense_like_the_readable_condense(horizon: int) -> None:
    rng = np.random.default_rng(horizon)
    for rows in (False, True):
        problem = random_problem(rng, horizon)
        A = problem.A + rng.normal(scale=0.05, size=problem.A.shape)
        B = problem.B + rng.normal(scale=0.05, size=problem.B.shape)
        problem = replace(problem, A=A, B=B)
        if rows:
            problem = _with_rows(problem, rng)
        assert not ck.is_unicycle(problem.A, problem.B)
        fast, reference = condense_fast(problem), condense(problem)
        for name in QP_FIELDS:
            np.testing.assert_allclose(getattr(fast, name), getattr(reference, name), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("horizon", (1, 2, 3, 5, 8, 20))
@pytest.mark.parametrize("seed", range(4))
def test_both_paths_write_the_same_values(horizon: int, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    plain = random_problem(rng, horizon)
    with_rows = _with_rows(plain, rng)
    for problem in (plain, with_rows, with_random_deadband(plain, rng), with_random_deadband(with_rows, rng)):
        _assert_same_values(*_both_paths(problem))


def test_both_paths_write_the_same_values_on_a_real_runs_problems() -> None:
    problems = []
    for path, overrides in (("curved", []), ("turn", ["formation.deadband_m=0.05"])):
        sim = Simulation(build_scenario(resolve_settings("dual", None, overrides), path), duration_s=1.5)
        for controller in sim.controllers:
            controller.keep_problems = True
        sim.run()
        problems += [p for c in sim.controllers for p in c.problems]
    assert any(p.inequalities is not None and p.inequalities.count for p in problems)
    assert any(p.state_terms.has_deadband() for p in problems)
    for problem in problems:
        assert ck.is_unicycle(problem.A, problem.B)
        _assert_same_values(*_both_paths(problem))
