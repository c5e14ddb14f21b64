"""The compiled core against the readable oracle (agreement only, no timing).

The oracle is :func:`condense`, :func:`rollout`, :func:`linearize`, the
controller's readable loop and :class:`ReferenceBackend` (``daqp.solve``); the
core is the kernels of :mod:`formation_mpc.core` (condensing, DAQP's C routine
through ctypes, the compiled loop) behind :class:`DenseBackend`.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import product

import numpy as np
import pytest

from formation_mpc.control.controller import RobotController
from formation_mpc.core import daqp_c
from formation_mpc.core import model_kernels as kernels
from formation_mpc.core.condense_kernels import condense_qp
from formation_mpc.qp.condense import (
    DenseWorkspace,
    condense,
    condense_fast,
    kernel_dynamics,
    kernel_params,
    kernel_terms,
)
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.problem import StateInequalities
from formation_mpc.qp.reference import ReferenceBackend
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


def _with_rows(problem, rng: np.random.Generator, c: int):  # noqa: ANN001, ANN202
    """``problem`` with ``c`` random soft inequality rows per stage."""
    T = problem.horizon
    rows = rng.normal(size=(T, c, 4))
    upper = rng.normal(size=(T, c)) + rows[:, :, :2] @ problem.x0[:2]
    return replace(problem, inequalities=StateInequalities(rows, upper, 50.0, 0.5))


@pytest.mark.parametrize("horizon", (1, 4, 10))
@pytest.mark.parametrize("seed", SEEDS)
def test_condense_fast_with_inequality_rows_equals_condense(horizon: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    problem = _with_rows(random_problem(rng, horizon), rng, int(rng.integers(1, 4)))
    reference, fast = condense(problem), condense_fast(problem)
    assert fast.n_inequality == reference.n_inequality == problem.inequalities.upper.size
    for name in QP_FIELDS:
        np.testing.assert_allclose(getattr(fast, name), getattr(reference, name), rtol=1e-10, atol=1e-10)


def test_condense_fast_reuses_and_grows_its_workspace() -> None:
    rng = np.random.default_rng(42)
    workspace = DenseWorkspace.for_sizes(5, 6)
    for _ in range(5):
        problem = random_problem(rng, 5)
        fast = condense_fast(problem, workspace)
        assert np.shares_memory(fast.H, workspace.H)
        np.testing.assert_allclose(fast.H, condense(problem).H, rtol=1e-10, atol=1e-10)
    other = condense_fast(random_problem(rng, 3), workspace)  # another horizon: fresh buffers
    assert other.H.shape == (6, 6) and not np.shares_memory(other.H, workspace.H)


def test_condense_kernel_uncompiled_equals_condense() -> None:
    rng = np.random.default_rng(7)
    problem = _with_rows(random_problem(rng, 4), rng, 2)
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(4, terms[1].shape[1], 2)
    dyn, params = kernel_dynamics(problem), kernel_params(problem)
    n, m_g, constant = _interpreted(condense_qp)(dyn, terms, params, ws.buffers())
    got, reference = ws.qp(n, m_g, constant, 0), condense(problem)
    for name in QP_FIELDS:
        np.testing.assert_allclose(getattr(got, name), getattr(reference, name), rtol=1e-10, atol=1e-10)
    assert constant == pytest.approx(reference.constant, rel=1e-10)


def test_daqp_struct_layout_is_checked_at_import(monkeypatch: pytest.MonkeyPatch) -> None:
    daqp_c.check_layout()  # the installed daqp has the verified layout
    monkeypatch.setattr(daqp_c, "_S_ITER_LIMIT", 12)  # a misread settings struct is refused
    with pytest.raises(ImportError, match="layout"):
        daqp_c.check_layout()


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


@pytest.mark.parametrize("compiled", [True, False])
def test_rollout_and_linearization_in_one_pass_are_the_two_kernels_bit_for_bit(compiled: bool) -> None:
    rng = np.random.default_rng(4)
    one_pass = kernels.rollout_linearize_into if compiled else _interpreted(kernels.rollout_linearize_into)
    for horizon in HORIZONS:
        x0 = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-40, 40), rng.uniform(-3, 3)])
        u = rng.uniform(-2, 2, (horizon, 2))
        states, A, C = (np.full(shape, np.nan) for shape in ((horizon + 1, 4), (horizon, 4, 4), (horizon, 4)))
        one_pass(x0, u, 0.05, states, A, C)
        want, A_want, C_want = np.empty((horizon + 1, 4)), np.empty((horizon, 4, 4)), np.empty((horizon, 4))
        kernels.rollout_into(x0, u, 0.05, want)
        kernels.linearize_into(want, 0.05, A_want, C_want)
        for got, expected in ((states, want), (A, A_want), (C, C_want)):
            np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("horizon", (3, 5, 10))
def test_fast_backend_solves_like_the_reference_backend(horizon: int) -> None:
    rng = np.random.default_rng(11)
    fast, reference = DenseBackend(), ReferenceBackend()
    for i in range(20):
        problem = random_problem(rng, horizon)
        if i % 2:
            problem = _with_rows(problem, rng, 2)
        a, b = fast.solve(problem), reference.solve(problem)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.u, b.u, atol=1e-9)


def test_fast_backend_reports_an_infeasible_problem_and_recovers() -> None:
    rng = np.random.default_rng(2)
    backend = DenseBackend()
    problem = random_problem(rng, 5)
    problem.bounds.v_min = 10.0  # above v_max: no input sequence satisfies the speed window
    failed = backend.solve(problem)
    assert not failed.ok and failed.u is None
    good = random_problem(rng, 5)
    np.testing.assert_allclose(backend.solve(good).u, ReferenceBackend().solve(good).u, atol=1e-9)


def test_controller_follows_the_backend_path_and_keeps_problems_on_request() -> None:
    settings = resolve_settings("dual", None, [])
    assert RobotController(settings, DenseBackend()).compiled
    assert not RobotController(settings, ReferenceBackend()).compiled
    scenario = build_scenario(settings, "curved")
    sim = Simulation(scenario, duration_s=0.5)
    for controller in sim.controllers:
        controller.keep_problems = True
    log = sim.run()
    kept = sum(len(c.problems) for c in sim.controllers)
    assert kept == int(np.sum(log.iterations)) > 0


@pytest.mark.parametrize("strategy", ["single", "dual"])
@pytest.mark.parametrize("path", PAPER_PATHS)
def test_core_simulation_equals_the_readable_oracle_at_every_step(strategy: str, path: str) -> None:
    # the controllers' equality; the safety filter's QP downstream turns 1e-12 differences into 4e-9
    scenario = build_scenario(resolve_settings(strategy, None, ["safety.filter=false"]), path)
    n = scenario.formation.size
    fast = Simulation(scenario, backends=[DenseBackend() for _ in range(n)]).run()
    reference = Simulation(scenario, backends=[ReferenceBackend() for _ in range(n)]).run()
    assert fast.outcome == reference.outcome
    assert fast.steps == reference.steps
    np.testing.assert_allclose(fast.inputs, reference.inputs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.states, reference.states, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.iterations, reference.iterations)


CORE_CASES = [
    ("hybrid", "turn", []),
    ("dual", "turn", ["formation.deadband_m=0.05"]),
    ("dual", "curved", ["noise.measurement_position_std=0.02", "noise.actuation_std=0.05"]),
    ("single", "straight", ["faults.stop_robot=0", "faults.stop_time_s=3"]),
    ("dual", "composite", ['formation.shape="grid:3x2:0.5"', "strategy.formation_frame=path"]),
]


@pytest.mark.parametrize("strategy, path, overrides", CORE_CASES)
def test_team_step_equals_planning_robot_by_robot(strategy: str, path: str, overrides: list[str]) -> None:
    scenario = build_scenario(resolve_settings(strategy, None, overrides), path)
    logs = []
    for use_core in (True, False):
        sim = Simulation(scenario, duration_s=8.0, seed=4)
        sim.team.use_core = None if use_core else False
        logs.append(sim.run())
        assert (sim.team.core is not None) == use_core
    core, robot_by_robot = logs
    assert core.outcome == robot_by_robot.outcome and core.steps == robot_by_robot.steps
    np.testing.assert_allclose(core.states, robot_by_robot.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(core.predictions, robot_by_robot.predictions, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(core.fallbacks, robot_by_robot.fallbacks)
    np.testing.assert_array_equal(core.iterations, robot_by_robot.iterations)


def test_two_runs_of_one_scenario_are_bit_identical_on_the_core() -> None:
    # the core's buffers (term rows, DAQP structs) are reused from robot to robot and from run to run:
    # nothing written by one robot or one run may leak into the next
    scenario = build_scenario(resolve_settings("dual", None, ["formation.deadband_m=0.05"]), "turn")
    logs = []
    for _ in range(2):
        sim = Simulation(scenario, duration_s=3.0, seed=1)
        logs.append(sim.run())
        assert sim.team.core is not None
    first, second = logs
    for name in ("states", "inputs", "predictions", "iterations"):
        a, b = np.asarray(getattr(first, name)), np.asarray(getattr(second, name))
        assert a.shape == b.shape and np.array_equal(a, b), name


def test_daqp_structs_written_as_words_match_daqp_solve() -> None:
    # problem and result are int64 words (two int32 fields in one); a negative exit flag reads back negative
    H, f = np.eye(2), np.zeros(2)
    A = np.array([[1.0, 1.0]])
    upper, lower = np.array([1.0, 1.0, -3.0]), np.array([-1.0, -1.0, -5.0])  # x0 + x1 <= -3: infeasible
    problem, result = daqp_c.struct_buffers()
    flag, _ = daqp_c.quadprog(
        (H.ravel(), f, A.ravel(), upper, lower, np.zeros(3, dtype=np.int32), np.zeros(2), np.zeros(3)),
        (2, 3, 2), (problem, result, daqp_c.settings_buffer()),
    )
    assert flag == -1  # infeasible
    assert problem[0] == 2 | (3 << 32) and problem[1] == 2


def test_rows_that_cannot_bind_within_the_box_are_dropped_and_the_rest_keep_their_order() -> None:
    from formation_mpc.core.qp_kernel import drop_rows_that_cannot_bind

    n = 2  # box [-1, 1] x [-1, 2]
    rows = np.array([[1.0, 1.0], [1.0, 0.0], [-1.0, 2.0], [0.0, 1.0], [1.0, -1.0]])
    row_upper = np.array([3.0 + 1e-3, 0.5, 10.0, 2.0, 10.0])  # 0: x0 + x1 <= 3 at most: cannot bind
    row_lower = np.array([-5.0, -5.0, -5.0 - 1e-3, -5.0, -3.0 + 1e-3])
    # 1 binds (x0 <= 0.5); 2 ranges over [-3, 5]: cannot bind; 3 reaches its bound 2 exactly (kept:
    # within the margin); 4 reaches -3, below its bound -3 + 1e-3 (kept)
    for drop in (drop_rows_that_cannot_bind, _interpreted(drop_rows_that_cannot_bind)):
        A_g = rows.ravel().copy()
        upper = np.concatenate([[1.0, 2.0], row_upper])
        lower = np.concatenate([[-1.0, -1.0], row_lower])
        kept = drop((A_g, upper, lower), n, 5)
        assert kept == 3
        np.testing.assert_array_equal(A_g[: 3 * n].reshape(3, n), rows[[1, 3, 4]])
        np.testing.assert_array_equal(upper[n : n + 3], row_upper[[1, 3, 4]])
        np.testing.assert_array_equal(lower[n : n + 3], row_lower[[1, 3, 4]])
        np.testing.assert_array_equal(upper[:n], [1.0, 2.0])


@pytest.mark.parametrize("seed", range(6))
def test_rows_that_cannot_bind_read_through_the_unicycle_rows_sparsity_drop_the_same_rows(seed: int) -> None:
    """``drop_rows_that_cannot_bind(..., horizon)`` sums the speed and yaw-rate rows over their nonzero
    columns only: on condensed QPs (with and without inequality rows) it keeps what the dense sums keep."""
    from formation_mpc.core.qp_kernel import drop_rows_that_cannot_bind

    rng = np.random.default_rng(seed)
    dropped = 0
    for horizon, c in product((1, 5, 10), (0, 2)):
        problem = random_problem(rng, horizon)
        problem = _with_rows(problem, rng, c) if c else problem
        terms = kernel_terms(problem)
        ws = DenseWorkspace.for_sizes(horizon, terms[1].shape[1], terms[5].shape[1])
        n, m_g, _ = condense_qp(kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers())
        ws.upper[n : n + horizon] = rng.uniform(-1.0, 3.0, horizon)  # speed rows that bind, some of them
        kept = []
        for drop, columns in product((drop_rows_that_cannot_bind, _interpreted(drop_rows_that_cannot_bind)),
                                     (0, horizon)):
            qp = (ws.A_g.copy(), ws.upper.copy(), ws.lower.copy())
            rows = drop(qp, n, m_g, columns)
            kept.append((rows, qp[0][: rows * n], qp[1][: n + rows], qp[2][: n + rows]))
        dropped += m_g - kept[0][0]
        for other in kept[1:]:
            assert other[0] == kept[0][0]
            for a, b in zip(other[1:], kept[0][1:], strict=True):
                np.testing.assert_array_equal(a, b)
    assert dropped > 0


class _Weave:
    """A user controller that weaves: its input depends on the state, so every step differs."""

    def act(self, observation):  # noqa: ANN001, ANN201
        _x, _y, theta, v = observation.state
        return np.array([1.5 * (0.6 - v), 0.8 * np.sin(3.0 * observation.t) - 0.5 * theta])


@pytest.mark.parametrize("strategy, path, users", [
    ("single", "turn", (0,)),  # the leader user-driven: every follower reads its rollout
    ("dual", "curved", (2,)),  # a follower in the middle of the solve order
    ("hybrid", "composite", (1, 3)),
])
def test_a_team_with_user_controllers_plans_on_the_core_as_robot_by_robot(
    strategy: str, path: str, users: tuple[int, ...]
) -> None:
    scenario = build_scenario(resolve_settings(strategy, None, []), path)
    logs = []
    for use_core in (True, False):
        sim = Simulation(scenario, duration_s=6.0, seed=4, controllers={i: _Weave() for i in users})
        sim.team.use_core = None if use_core else False
        logs.append(sim.run())
        assert (sim.team.core is not None) == use_core and sim._plain is None
    core, robot_by_robot = logs
    assert core.outcome == robot_by_robot.outcome and core.steps == robot_by_robot.steps
    np.testing.assert_allclose(core.states, robot_by_robot.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(core.inputs, robot_by_robot.inputs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(core.predictions, robot_by_robot.predictions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(core.references, robot_by_robot.references, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(core.iterations, robot_by_robot.iterations)
    np.testing.assert_array_equal(core.fallbacks, robot_by_robot.fallbacks)
    assert np.all(core.iterations[:, list(users)] == 0)
    assert np.all(core.step_times_s[:10] > 0.0)  # (a braking team plans nothing: 0 then)
