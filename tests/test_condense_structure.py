"""The compiled condensing's reliance on the unicycle's structure (``core/condense_kernels.py``).

:func:`condense_qp` condenses dynamics with the unicycle's sparsity
(:func:`is_unicycle`) and refuses any other. So: the structure holds for what
the controller's linearizations write (the compiled ``linearize_into`` and the
readable ``linearize`` of a real run's logged problems), any entry off the
structure is refused (a flag, never a wrong QP), and the QP it writes equals
the readable :func:`condense`'s, every entry written (buffers NaN-filled
first), on random problems with and without inequality rows and dead-bands
and on the problems a real run solves.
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
from test_fast_path import QP_FIELDS

OFF_STRUCTURE_A = [(i, j) for i, j in product(range(4), range(4)) if not (i < 2 and j >= 2)]
OFF_STRUCTURE_B = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (3, 1)]


def _with_rows(problem, rng: np.random.Generator, c: int = 2):  # noqa: ANN001, ANN202
    """``problem`` with ``c`` random soft inequality rows per stage, one of them absent."""
    T = problem.horizon
    rows = rng.normal(size=(T, c, 4))
    upper = rng.normal(size=(T, c)) + rows[:, :, :2] @ problem.x0[:2]
    upper[0, 0] = ck.NO_BOUND
    return replace(problem, inequalities=StateInequalities(rows, upper, 50.0, 0.5))


def _compiled_and_readable(problem) -> tuple:  # noqa: ANN001
    """The compiled condensing of ``problem`` into NaN-filled buffers, and the readable one."""
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(problem.horizon, terms[1].shape[1], terms[5].shape[1])
    for buffer in (ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower, ws.stages, ws.work):
        buffer[...] = np.nan
    fast = condense_fast(problem, ws)
    return fast, condense(problem)


def _assert_same_qp(fast, reference) -> None:  # noqa: ANN001
    for name in QP_FIELDS:
        got = getattr(fast, name)
        assert not np.isnan(got).any(), name  # every entry written
        np.testing.assert_allclose(got, getattr(reference, name), rtol=1e-10, atol=1e-10, err_msg=name)
    assert fast.constant == pytest.approx(reference.constant, rel=1e-10, abs=1e-10)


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


def test_any_entry_off_the_structure_is_refused() -> None:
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


def test_dynamics_of_another_structure_are_refused_by_the_kernel_and_reported_by_the_backend() -> None:
    from formation_mpc.qp.dense import DenseBackend

    rng = np.random.default_rng(3)
    problem = random_problem(rng, 5)
    problem = replace(problem, A=problem.A + rng.normal(scale=0.05, size=problem.A.shape))
    assert not ck.is_unicycle(problem.A, problem.B)
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(5, terms[1].shape[1], terms[5].shape[1])
    n, m_g, constant = ck.condense_qp(kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers())
    assert (n, m_g) == (-1, 0) and np.isnan(constant)
    with pytest.raises(ValueError, match="unicycle"):
        condense_fast(problem)
    solution = DenseBackend().solve(problem)  # a solver failure, counted, never a crash
    assert not solution.ok and solution.status == "unsupported_dynamics"
    assert condense(problem).H.shape == (10, 10)  # the readable condensing takes any dynamics


@pytest.mark.parametrize("horizon", (1, 2, 3, 5, 8, 20))
@pytest.mark.parametrize("seed", range(4))
def test_the_kernel_writes_the_readable_qp(horizon: int, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    plain = random_problem(rng, horizon)
    with_rows = _with_rows(plain, rng)
    for problem in (plain, with_rows, with_random_deadband(plain, rng), with_random_deadband(with_rows, rng)):
        _assert_same_qp(*_compiled_and_readable(problem))


def test_the_kernel_writes_the_readable_qp_on_a_real_runs_problems() -> None:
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
        _assert_same_qp(*_compiled_and_readable(problem))
