"""One robot's iterative MPC (control/controller.py, section IV-C) against hand-worked plans.

A scripted backend returns chosen plans, so the re-linearization loop, the
stopping rule (summed |du| below ``du_tolerance``), the warm start and the
fallbacks (shifted plan within the input bounds, then braking) can be checked
step by step; the braking plan and the clipping are worked out by hand.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_mpc.control.controller import CompiledLoop, RobotController, braking_plan
from formation_mpc.control.costs import tracking_terms
from formation_mpc.qp import Bounds
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.problem import MpcProblem, QpSolution
from formation_mpc.qp.reference import ReferenceBackend
from formation_mpc.settings.schema import paper_config
from formation_mpc.world.model import linearize, rollout

SETTINGS = paper_config("single")
BOUNDS = Bounds(a_max=5.0, omega_max=2.0, v_min=0.0, v_max=5.0, domega_step_max=0.25)


class Scripted:
    """A backend returning the plans it is given, in order (None = a failed solve); not compiled, so
    the controller runs its readable loop through :meth:`solve`."""

    compiled = False

    def __init__(self, plans: list[np.ndarray | None]) -> None:
        self.plans = list(plans)
        self.problems: list[MpcProblem] = []

    def solve(self, problem: MpcProblem) -> QpSolution:
        self.problems.append(problem)
        u = self.plans.pop(0)
        if u is None:
            return QpSolution(u=None, status="scripted_failure", solve_time_s=1e-6)
        return QpSolution(u=np.array(u, dtype=float), status="optimal", solve_time_s=2e-6, iterations=1)


def terms(horizon: int = 5):
    ref = np.column_stack([np.linspace(0.1, 0.5, horizon), np.zeros(horizon), np.zeros(horizon),
                           np.full(horizon, 2.0)])
    return tracking_terms(ref, np.asarray(SETTINGS.weights.q), np.asarray(SETTINGS.weights.qf))


def test_braking_plan_hand_computed() -> None:
    """v = 1 m/s, dt 0.05 s, a_max 5: a = -5 until stopped (v 0.75, 0.5, 0.25, 0), then 0;
    omega from 1.0 rad/s towards 0 by at most 0.25 rad/s per step."""
    u = braking_plan(np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.3, 1.0]), BOUNDS, 6, 0.05)
    np.testing.assert_allclose(u[:, 0], [-5, -5, -5, -5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(u[:, 1], [0.75, 0.5, 0.25, 0.0, 0.0, 0.0], atol=1e-12)
    # reversing at 1 m/s and turning right: a = +5 until stopped, omega up to 0 by 0.25 per step
    u = braking_plan(np.array([0.0, 0.0, 0.0, -1.0]), np.array([0.0, -1.0]), BOUNDS, 6, 0.05)
    np.testing.assert_allclose(u[:, 0], [5, 5, 5, 5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(u[:, 1], [-0.75, -0.5, -0.25, 0.0, 0.0, 0.0], atol=1e-12)
    # slow enough to stop within one step: a = -v / dt exactly
    u = braking_plan(np.array([0.0, 0.0, 0.0, 0.1]), np.array([0.0, -0.1]), BOUNDS, 2, 0.05)
    np.testing.assert_allclose(u, [[-2.0, 0.0], [0.0, 0.0]], atol=1e-12)


def test_warm_start_shifts_the_plan_and_repeats_its_last_input() -> None:
    c = RobotController(SETTINGS, Scripted([]))
    np.testing.assert_array_equal(c.warm_start(), np.zeros((5, 2)))
    c.plan = np.arange(10.0).reshape(5, 2)
    np.testing.assert_array_equal(c.warm_start(), [[2, 3], [4, 5], [6, 7], [8, 9], [8, 9]])


def test_clip_holds_the_inputs_and_the_yaw_rate_change_bound() -> None:
    c = RobotController(SETTINGS, Scripted([]))
    step = SETTINGS.limits.domega_max * SETTINGS.mpc.dt  # 0.25 rad/s per step
    w_max = SETTINGS.limits.omega_max
    u = np.array([[9.0, 2.0], [-9.0, 2.0], [1.0, 3.0], [0.0, -3.0], [0.0, 0.0]])
    out = c._clip(u, np.array([0.0, 1.5]))
    np.testing.assert_allclose(out[:, 0], [5.0, -5.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(out[:, 1], [1.75, 2.0, w_max, w_max - step, w_max - 2 * step])
    # the same to the right: clipped at -omega_max
    out = c._clip(-u, np.array([0.0, -1.5]))
    np.testing.assert_allclose(out[:, 1], [-1.75, -2.0, -w_max, -w_max + step, -w_max + 2 * step])


def test_compiled_loop_copies_only_what_is_not_c_contiguous() -> None:
    """The compiled loop passes C-contiguous float64 terms as they are and copies the others."""
    loop = CompiledLoop(RobotController(SETTINGS, DenseBackend()))
    t = terms()
    packed = loop.terms(t, None)
    assert packed[0] is t.rows and packed[1] is t.targets and packed[2] is t.weights
    strided = replace(t, rows=np.asfortranarray(t.rows), targets=t.targets.astype(np.float32))
    out = loop.terms(strided, None)
    assert out[0] is not strided.rows and out[1] is not strided.targets
    for a in out[:3]:
        assert a.flags.c_contiguous and a.dtype == np.float64
    np.testing.assert_array_equal(out[0], t.rows)
    np.testing.assert_allclose(out[1], t.targets, rtol=1e-6)


def test_plan_change_is_the_summed_absolute_difference() -> None:
    """Plans [[1, -2], [0.5, 0]] after the zero warm start: sum |du| = 3.5 (the signed sum is -0.5,
    the largest entry 2). With du_tolerance 3.5 the loop iterates again (strict), just above it stops."""
    short = replace(SETTINGS, mpc=replace(SETTINGS.mpc, horizon=2))
    p = np.array([[1.0, -2.0], [0.5, 0.0]])
    for tolerance, iterations in ((3.5, 2), (3.5 + 1e-9, 1)):
        s = replace(short, mpc=replace(short.mpc, du_tolerance=tolerance))
        c = RobotController(s, Scripted([p, p]))
        assert c.solve(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(2), terms(2)).iterations == iterations


def test_iterations_stop_when_the_plan_stops_changing() -> None:
    """Iterate until sum |du| < 0.01: plans A, A + 0.001 (change 0.01 * ... below the tolerance)."""
    a = np.tile([1.0, 0.2], (5, 1))
    b = a + 0.0009  # summed change 10 * 0.0009 = 0.009 < 0.01
    backend = Scripted([a, b, a, a, a])
    c = RobotController(SETTINGS, backend)
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    result = c.solve(x0, np.zeros(2), terms())
    assert result.iterations == 2 and len(backend.problems) == 2
    assert result.fallback is None and result.qp_failures == 0
    np.testing.assert_array_equal(result.u, b)
    np.testing.assert_allclose(result.prediction, rollout(x0, b, 0.05), atol=1e-12)
    np.testing.assert_array_equal(c.plan, b)
    # the first problem is linearized around the warm start (zeros), the second around plan a
    first, second = backend.problems
    np.testing.assert_array_equal(first.u_guess, np.zeros((5, 2)))
    np.testing.assert_allclose(first.A, linearize(rollout(x0, np.zeros((5, 2)), 0.05)[:-1], np.zeros((5, 2)),
                                                  0.05)[0])
    np.testing.assert_allclose(second.A, linearize(rollout(x0, a, 0.05)[:-1], a, 0.05)[0])
    np.testing.assert_array_equal(second.x0, x0)
    assert second.bounds.domega_step_max == pytest.approx(0.25)
    assert result.qp_times_s == [2e-6, 2e-6]


def test_a_change_equal_to_the_tolerance_is_not_converged() -> None:
    """The loop stops when sum |du| < du_tolerance, strictly: a change of exactly 0.01 iterates again."""
    b = np.zeros((5, 2))
    b[0, 0] = 0.01
    backend = Scripted([b, b])
    controller = RobotController(SETTINGS, backend)
    result = controller.solve(np.array([0, 0, 0, 1.0]), np.zeros(2), terms())
    assert result.iterations == 2
    assert 0.0 <= result.step_time_s < 60.0 and result.step_time_s >= sum(result.qp_times_s) - 1e-3


def test_iterations_are_capped_at_max_iterations() -> None:
    plans = [np.full((5, 2), k + 1.0) for k in range(10)]
    c = RobotController(SETTINGS, Scripted(plans))
    result = c.solve(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(2), terms())
    assert result.iterations == SETTINGS.mpc.max_iterations == 5
    np.testing.assert_array_equal(result.u, plans[4])


def test_failed_solve_keeps_the_last_good_iterate() -> None:
    a = np.tile([0.5, 0.1], (5, 1))
    c = RobotController(SETTINGS, Scripted([a, None]))
    result = c.solve(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(2), terms())
    assert result.iterations == 2 and result.qp_failures == 1
    assert result.fallback is None
    np.testing.assert_array_equal(result.u, a)


def test_fallbacks_shift_then_brake() -> None:
    """No plan: brake. A plan: shifted (and clipped) for T - 1 failed steps, then brake; a success resets."""
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    c = RobotController(SETTINGS, Scripted([None] * 20 + [np.zeros((5, 2))]))
    first = c.solve(x0, np.array([0.0, 1.0]), terms())
    assert first.fallback == "brake"
    np.testing.assert_allclose(first.u, braking_plan(x0, np.array([0.0, 1.0]), c.bounds, 5, 0.05))
    c.plan = np.tile([9.0, 0.0], (5, 1))  # a plan beyond the bounds: the shifted plan is clipped
    c.consecutive_fallbacks = 0
    kinds = []
    for _ in range(6):
        r = c.solve(x0, np.zeros(2), terms())
        kinds.append(r.fallback)
        if r.fallback == "shifted":
            assert np.all(np.abs(r.u[:, 0]) <= 5.0)
        np.testing.assert_allclose(r.prediction, rollout(x0, r.u, 0.05), atol=1e-12)
    assert kinds == ["shifted"] * 4 + ["brake", "brake"]
    c.backend.plans = [np.zeros((5, 2))] * 5
    assert c.solve(x0, np.zeros(2), terms()).fallback is None
    assert c.consecutive_fallbacks == 0


def test_solution_is_the_qp_optimum_of_the_last_linearization() -> None:
    """With the real dense backend: the final plan solves the problem built around it (a fixed point
    of the re-linearization, to the tolerance), and beats nearby feasible plans on that problem."""
    settings = replace(SETTINGS, mpc=replace(SETTINGS.mpc, max_iterations=20, du_tolerance=1e-9))
    c = RobotController(settings, ReferenceBackend(), keep_problems=True)
    x0 = np.array([0.0, 0.05, 0.1, 1.0])
    result = c.solve(x0, np.zeros(2), terms())
    assert result.fallback is None and result.iterations < 20
    last = c.problems[-1]
    np.testing.assert_allclose(last.u_guess, result.u, atol=1e-6)
    best = last.cost(result.u)
    rng = np.random.default_rng(0)
    for _ in range(20):
        other = result.u + 1e-3 * rng.normal(size=result.u.shape)
        if last.constraint_violation(other) == 0.0:
            assert last.cost(other) >= best - 1e-9


@settings(max_examples=25, deadline=None)
@given(
    st.integers(2, 8),
    st.integers(1, 6),
    st.floats(1e-4, 0.1),
    st.lists(st.floats(0.01, 5.0), min_size=4, max_size=4),
    st.floats(1.0, 6.0),
    st.floats(0.5, 3.0),
    st.integers(0, 2**31 - 1),
)
def test_compiled_iteration_equals_the_readable_loop_on_random_settings(
    horizon: int, iterations: int, tolerance: float, weights: list[float], a_max: float, omega_max: float,
    seed: int,
) -> None:
    """The compiled loop (core/robot_step.py) with the dense backend against the readable
    controller loop with the readable backend, for other horizons, iteration caps, tolerances,
    input weights and limits."""
    base = paper_config("dual")
    s = replace(
        base,
        mpc=replace(base.mpc, horizon=horizon, max_iterations=iterations, du_tolerance=tolerance),
        weights=replace(base.weights, r=tuple(weights[:2]), rd=tuple(weights[2:])),
        limits=replace(base.limits, a_max=a_max, omega_max=omega_max, v_min=0.0),
    )
    rng = np.random.default_rng(seed)
    x0 = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 2.0)])
    ref = np.column_stack([
        x0[0] + np.cos(x0[2]) * np.arange(1, horizon + 1) * 0.1 + rng.normal(0, 0.05, horizon),
        x0[1] + np.sin(x0[2]) * np.arange(1, horizon + 1) * 0.1 + rng.normal(0, 0.05, horizon),
        x0[2] + rng.normal(0, 0.2, horizon),
        rng.uniform(0.5, 3.0, horizon),
    ])
    q = np.array([500.0, 400.0, 20.0, 1.0])
    t = tracking_terms(ref, q, q * rng.uniform(0.1, 10.0, 4))
    u_prev = np.array([0.0, rng.uniform(-0.5, 0.5) * omega_max])
    fused = RobotController(s, DenseBackend())
    readable = RobotController(s, ReferenceBackend())
    assert fused.compiled and fused._core is not None and not readable.compiled and readable._core is None
    a, b = fused.solve(x0, u_prev, t), readable.solve(x0, u_prev, t)
    assert (a.iterations, a.qp_failures, a.fallback) == (b.iterations, b.qp_failures, b.fallback)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-7)
    np.testing.assert_allclose(a.prediction, b.prediction, rtol=0, atol=1e-7)


def test_problems_are_kept_only_on_request() -> None:
    c = RobotController(SETTINGS, Scripted([np.zeros((5, 2))] * 5))
    assert c.keep_problems is False
    c.solve(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(2), terms())
    assert c.problems == []


def test_compiled_loop_linearization_follows_horizon_and_step() -> None:
    """The compiled loop's input Jacobian, packed once per controller, and the compiled A and C
    (core/model_kernels.py) equal the readable linearization for every horizon and step (a B cached
    for another horizon or step would not)."""
    from formation_mpc.core.model_kernels import linearize_into

    rng = np.random.default_rng(5)
    for horizon, dt in ((5, 0.05), (5, 0.1), (3, 0.1), (3, 0.1), (7, 0.02)):
        s = replace(SETTINGS, mpc=replace(SETTINGS.mpc, horizon=horizon, dt=dt))
        A, B, C = CompiledLoop(RobotController(s, DenseBackend())).model
        x_bar, u_bar = rng.normal(size=(horizon, 4)), rng.normal(size=(horizon, 2))
        linearize_into(x_bar, dt, A, C)
        for got, want in zip((A, B, C), linearize(x_bar, u_bar, dt), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
