"""The formation dead-band: a window of free deviation, the excess beyond it squared.

Truths: the dead-band cost evaluated from its definition (the minimum over
the slack by enumeration, states stepped by hand), the CVXPY oracle (which
writes the cost in closed form, without slacks), the plain problem (a zero
half-width, or a window wide enough that the rows never leave it) and
optimality itself (random feasible points cost no less; SLSQP on the
closed-form cost finds the same minimum).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize

from formation_mpc.control.costs import formation_terms
from formation_mpc.qp.condense import DenseWorkspace, condense, condense_fast
from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.problem import MpcProblem, StateTerms
from formation_mpc.settings.schema import ConfigError, FormationSettings, resolve_settings
from problem_factory import dense_backend, random_problem
from test_condense import demanding_problem
from test_cvxpy_backend import linear_constraints

PROBLEMS = [(seed, horizon) for seed in range(8) for horizon in (3, 5, 10)]


def replace_terms(problem: MpcProblem, **changes: object) -> MpcProblem:
    """``problem`` with some fields of its state terms replaced."""
    return dataclasses.replace(problem, state_terms=dataclasses.replace(problem.state_terms, **changes))


def with_random_deadband(problem: MpcProblem, rng: np.random.Generator, share: float = 0.6) -> MpcProblem:
    """``problem`` with a random half-width in [0.02, 0.4] on about ``share`` of its rows, 0 elsewhere.

    The targets of :func:`random_problem` are off by about 0.2, so some rows
    end inside their window and some beyond it.
    """
    shape = problem.state_terms.targets.shape
    deadband = np.where(rng.random(shape) < share, rng.uniform(0.02, 0.4, shape), 0.0)
    return replace_terms(problem, deadband=deadband)


def deadband_problem(seed: int, horizon: int, demanding: bool = False) -> MpcProblem:
    """A random (or bound-pressing) problem with random dead-bands, reproducible by ``seed``."""
    if demanding:
        base = demanding_problem(seed, horizon)
    else:
        base = random_problem(np.random.default_rng(seed), horizon)
    return with_random_deadband(base, np.random.default_rng(500 + seed))


def hold_inputs(problem: MpcProblem) -> np.ndarray:
    """``a = 0``, ``omega = u_prev[1]``: feasible for every factory problem."""
    u = np.zeros((problem.horizon, 2))
    u[:, 1] = problem.u_prev[1]
    return u


def brute_force_cost(problem: MpcProblem, u: np.ndarray) -> float:
    """The cost from its definition: states stepped by hand, each slack minimized by enumeration."""
    st = problem.state_terms
    x = np.array(problem.x0, dtype=float)
    total = 0.0
    for k in range(problem.horizon):
        x = problem.A[k] @ x + problem.B[k] @ u[k] + problem.C[k]
        for j in range(st.targets.shape[1]):
            r = float(st.rows[k, j] @ x - st.targets[k, j])
            b = 0.0 if st.deadband is None else float(st.deadband[k, j])
            if b > 0:
                # min over |z| <= b of (r - z)^2: at an end of the interval or at the stationary point z = r
                candidates = [-b, b] + ([r] if -b <= r <= b else [])
                total += st.weights[k, j] * min((r - z) ** 2 for z in candidates)
            else:
                total += st.weights[k, j] * r**2
        before = problem.u_prev if k == 0 else u[k - 1]
        total += float(np.sum(problem.r * u[k] ** 2) + np.sum(problem.rd * (u[k] - before) ** 2))
    return total


def random_feasible_points(problem: MpcProblem, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """``count`` input sequences that satisfy every bound exactly (rejection around the hold inputs)."""
    hold = hold_inputs(problem)
    points: list[np.ndarray] = []
    for _ in range(100 * count):
        candidate = hold + rng.choice([0.01, 0.05, 0.2]) * rng.normal(size=hold.shape)
        if problem.constraint_violation(candidate) == 0.0:
            points.append(candidate)
            if len(points) == count:
                return points
    raise AssertionError("too few feasible points found")


# ---------------------------------------------------------------------------------------------- (1) cost


@pytest.mark.parametrize("seed", range(6))
def test_cost_equals_the_definition(seed: int) -> None:
    problem = deadband_problem(seed, horizon=6)
    rng = np.random.default_rng(seed + 90)
    inside = beyond = 0
    for scale in (0.0, 0.05, 0.5, 2.0):
        u = hold_inputs(problem) + scale * rng.normal(size=(6, 2))
        assert problem.cost(u) == pytest.approx(brute_force_cost(problem, u), rel=1e-10, abs=1e-12)
        st = problem.state_terms
        residual = np.einsum("kjs,ks->kj", st.rows, problem.predict(u)[1:]) - st.targets
        windowed = st.deadband > 0
        inside += int(np.sum(windowed & (np.abs(residual) < st.deadband)))
        beyond += int(np.sum(windowed & (np.abs(residual) > st.deadband)))
    assert inside > 0 and beyond > 0, "both sides of the window should be exercised"


def test_zero_deadband_cost_is_the_plain_cost_exactly() -> None:
    problem = random_problem(np.random.default_rng(3), horizon=5)
    zero = replace_terms(problem, deadband=np.zeros((5, 6)))
    u = np.random.default_rng(4).normal(size=(5, 2))
    assert zero.cost(u) == problem.cost(u)


def test_stack_concatenates_deadbands_and_keeps_none() -> None:
    rng = np.random.default_rng(0)

    def part(m: int, deadband: np.ndarray | None) -> StateTerms:
        return StateTerms(rng.normal(size=(4, m, 4)), rng.normal(size=(4, m)), rng.random((4, m)), deadband)

    plain = StateTerms.stack([part(2, None), part(3, None)])
    assert plain.deadband is None and not plain.has_deadband()
    band = rng.uniform(0.1, 1.0, (4, 3))
    mixed = StateTerms.stack([part(2, None), part(3, band), part(1, None)])
    assert mixed.deadband.shape == (4, 6) and mixed.has_deadband()
    np.testing.assert_array_equal(mixed.deadband[:, :2], 0.0)
    np.testing.assert_array_equal(mixed.deadband[:, 2:5], band)
    np.testing.assert_array_equal(mixed.deadband[:, 5], 0.0)
    assert not StateTerms.stack([part(2, np.zeros((4, 2)))]).has_deadband()


@pytest.mark.parametrize("seed", range(6))
def test_condensed_qp_is_the_cost_minimized_over_the_slacks(seed: int) -> None:
    problem = deadband_problem(seed, horizon=5)
    qp = condense(problem)
    st = problem.state_terms
    n_u = 10
    expected_rows = np.flatnonzero(st.deadband.ravel() > 0)  # all factory weights are positive
    np.testing.assert_array_equal(qp.slack_rows, expected_rows)
    n = n_u + qp.n_slack
    assert qp.H.shape == (n, n) and qp.f.shape == qp.lower.shape == qp.upper.shape == (n,)
    assert qp.A_g.shape == (10, n)
    np.testing.assert_array_equal(qp.A_g[:, n_u:], 0.0)
    np.testing.assert_array_equal(qp.upper[n_u:], st.deadband.ravel()[expected_rows])
    np.testing.assert_array_equal(qp.lower[n_u:], -st.deadband.ravel()[expected_rows])
    assert np.linalg.eigvalsh(qp.H).min() > 0

    def condensed(u: np.ndarray, z: np.ndarray) -> float:
        y = np.concatenate([u.ravel(), z])
        return float(0.5 * y @ qp.H @ y + qp.f @ y + qp.constant)

    rng = np.random.default_rng(seed + 30)
    b = st.deadband.ravel()[expected_rows]
    for scale in (0.0, 0.3, 2.0):
        u = hold_inputs(problem) + scale * rng.normal(size=(5, 2))
        residual = (np.einsum("kjs,ks->kj", st.rows, problem.predict(u)[1:]) - st.targets).ravel()
        best = np.clip(residual[expected_rows], -b, b)
        assert condensed(u, best) == pytest.approx(problem.cost(u), rel=1e-9)
        for _ in range(5):  # any other slack in the box costs more
            other = rng.uniform(-b, b)
            assert condensed(u, other) >= condensed(u, best) - 1e-9 * abs(problem.cost(u))


# ------------------------------------------------------------------------------------- (2) oracle


@pytest.fixture(scope="module")
def oracle() -> CvxpyBackend:
    return CvxpyBackend()


@pytest.mark.parametrize("fast", [False, None], ids=["reference", "default"])
@pytest.mark.parametrize(("seed", "horizon"), PROBLEMS)
def test_dense_agrees_with_the_oracle(
    oracle: CvxpyBackend, fast: bool | None, seed: int, horizon: int
) -> None:
    dense = dense_backend(fast)
    for demanding in (False, True):
        problem = deadband_problem(seed, horizon, demanding)
        assert problem.state_terms.has_deadband()
        expected = oracle.solve(problem)
        got = dense.solve(problem)
        assert expected.ok, expected.status
        assert got.ok, got.status
        assert got.u.shape == (horizon, 2)
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-5)


def test_the_oracle_problems_use_the_window() -> None:
    """The dead-band changes the answer, and optimal slacks sit both inside and on the window's edge."""
    at_edge = inside = changed = 0
    for seed, horizon in PROBLEMS:
        problem = deadband_problem(seed, horizon)
        plain = replace_terms(problem, deadband=None)
        u = dense_backend(False).solve(problem).u
        changed += int(np.max(np.abs(u - dense_backend(False).solve(plain).u)) > 1e-4)
        st = problem.state_terms
        residual = np.einsum("kjs,ks->kj", st.rows, problem.predict(u)[1:]) - st.targets
        windowed = st.deadband > 0
        inside += int(np.sum(windowed & (np.abs(residual) < st.deadband - 1e-6)))
        at_edge += int(np.sum(windowed & (np.abs(residual) > st.deadband + 1e-6)))
    assert changed == len(PROBLEMS)
    assert inside > 0 and at_edge > 0


# --------------------------------------------------------------------------------- (3) zero width


@pytest.mark.parametrize("fast", [False, None], ids=["reference", "default"])
@pytest.mark.parametrize("seed", range(8))
def test_zero_width_is_the_plain_problem(fast: bool | None, seed: int) -> None:
    for problem in (random_problem(np.random.default_rng(seed), 5), demanding_problem(seed, 5)):
        zero = replace_terms(problem, deadband=np.zeros_like(problem.state_terms.targets))
        plain = dense_backend(fast).solve(problem)
        got = dense_backend(fast).solve(zero)
        assert plain.ok and got.ok
        np.testing.assert_allclose(got.u, plain.u, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_a_window_on_a_zero_weight_row_is_harmless(seed: int) -> None:
    """A zero-weight row costs nothing with or without a window (and gets no slack)."""
    problem = random_problem(np.random.default_rng(seed), 5)
    weights = problem.state_terms.weights.copy()
    weights[:, 4:] = 0.0
    plain = replace_terms(problem, weights=weights)
    deadband = np.zeros_like(weights)
    deadband[:, 4:] = 0.3
    windowed = replace_terms(plain, deadband=deadband)
    assert condense(windowed).n_slack == 0
    got, expected = dense_backend(False).solve(windowed), dense_backend(False).solve(plain)
    assert got.ok and expected.ok
    np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------- (4) huge width


def with_formation_rows(problem: MpcProblem, rng: np.random.Generator, **kwargs: object) -> MpcProblem:
    """``problem`` with :func:`formation_terms` rows towards a target near its own targets appended."""
    st = problem.state_terms
    horizon = problem.horizon
    target_xy = st.targets[:, :2] + rng.normal(scale=0.3, size=(horizon, 2))
    target_theta = st.targets[:, 2] + rng.normal(scale=0.1, size=horizon)
    terms = formation_terms(target_xy, target_theta, 800.0, 2500.0, 40.0, **kwargs)
    return dataclasses.replace(problem, state_terms=StateTerms.stack([st, terms]))


@pytest.mark.parametrize("frame", ["global", "path"])
@pytest.mark.parametrize("fast", [False, None], ids=["reference", "default"])
@pytest.mark.parametrize("seed", range(6))
def test_huge_window_switches_the_formation_rows_off(fast: bool | None, seed: int, frame: str) -> None:
    for demanding in (False, True):
        base = demanding_problem(seed, 5) if demanding else random_problem(np.random.default_rng(seed), 5)
        rng = np.random.default_rng(seed + 20)
        frame_yaw = rng.uniform(-np.pi, np.pi, 5) if frame == "path" else None
        windowed = with_formation_rows(base, np.random.default_rng(seed), frame_yaw=frame_yaw, deadband_m=1e4)
        st = windowed.state_terms
        weights = st.weights.copy()
        weights[:, -3:-1] = 0.0  # the formation x and y rows; the heading row stays
        off = replace_terms(windowed, weights=weights, deadband=None)
        got, expected = dense_backend(fast).solve(windowed), dense_backend(fast).solve(off)
        assert got.ok and expected.ok
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-6)
        if not demanding:  # (the bounds pin the demanding problems' inputs whatever the rows ask)
            # and the rows did matter without the window
            plain = replace_terms(windowed, deadband=None)
            assert np.max(np.abs(dense_backend(fast).solve(plain).u - expected.u)) > 1e-3


def test_formation_terms_deadband_layout() -> None:
    rng = np.random.default_rng(1)
    xy, theta = rng.normal(size=(4, 2)), rng.normal(size=4)
    plain = formation_terms(xy, theta, 1.0, 2.0, 3.0)
    assert plain.deadband is None
    assert formation_terms(xy, theta, 1.0, 2.0, 3.0, deadband_m=0.0).deadband is None
    band = formation_terms(xy, theta, 1.0, 2.0, 3.0, frame_yaw=rng.normal(size=4), deadband_m=0.05)
    np.testing.assert_array_equal(band.deadband[:, :2], 0.05)
    np.testing.assert_array_equal(band.deadband[:, 2], 0.0)
    same = formation_terms(xy, theta, 1.0, 2.0, 3.0, deadband_m=0.05)
    for name in ("rows", "targets", "weights"):
        np.testing.assert_array_equal(getattr(same, name), getattr(plain, name))
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="deadband_m"):
            formation_terms(xy, theta, 1.0, 2.0, 3.0, deadband_m=bad)


# ------------------------------------------------------------------------------- (5) optimality


@pytest.mark.parametrize("demanding", [False, True], ids=["random", "demanding"])
@pytest.mark.parametrize("seed", range(5))
def test_dense_solution_is_optimal(seed: int, demanding: bool) -> None:
    horizon = 5
    problem = deadband_problem(seed, horizon, demanding)
    solution = dense_backend(False).solve(problem)
    assert solution.ok, solution.status
    u_star = solution.u
    assert problem.constraint_violation(u_star) <= 1e-9
    best = problem.cost(u_star)

    # 200 feasible perturbations: steps from the solution towards random feasible points
    rng = np.random.default_rng(seed + 40)
    for point in random_feasible_points(problem, rng, 200):
        step = 10.0 ** rng.uniform(-3.0, 0.0)
        candidate = u_star + step * (point - u_star)
        assert problem.constraint_violation(candidate) <= problem.constraint_violation(u_star)
        assert best <= problem.cost(candidate) + 1e-12 * best

    # SLSQP on the closed-form cost (continuously differentiable) under the bounds
    g_mat, e_vec = linear_constraints(problem)
    start = hold_inputs(problem).ravel()
    # SLSQP's ftol is absolute: a cost of order one; 1e-14 is a few ulp of it (at 1e-15, below that,
    # the SLSQP of scipy >= 1.16 can stop at the optimum with "positive directional derivative")
    scale = 1.0 / problem.cost(start.reshape(horizon, 2))
    result = minimize(
        lambda z: scale * problem.cost(z.reshape(horizon, 2)),
        start,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda z: g_mat @ z + e_vec, "jac": lambda z: g_mat}],
        options={"ftol": 1e-14, "maxiter": 2000},
    )
    assert result.success, result.message
    slsqp_u = result.x.reshape(horizon, 2)
    assert problem.constraint_violation(slsqp_u) <= 1e-8
    assert problem.cost(slsqp_u) == pytest.approx(best, rel=1e-6)


# --------------------------------------------------------------------------------- fast fallback


def test_compiled_condensing_builds_the_slacks_and_keeps_its_workspace() -> None:
    rng = np.random.default_rng(17)
    fast, reference = DenseBackend(), dense_backend(False)
    workspace = DenseWorkspace.for_sizes(5, 20)
    for i in range(6):
        problem = random_problem(rng, 5)
        if i % 2:
            problem = with_random_deadband(problem, rng)
            qp, expected_qp = condense_fast(problem, workspace), condense(problem)
            assert qp.n_slack == expected_qp.n_slack > 0
            np.testing.assert_allclose(qp.H, expected_qp.H, rtol=1e-12, atol=1e-9)
        got, expected = fast.solve(problem), reference.solve(problem)
        assert got.ok and expected.ok
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-9)


# ------------------------------------------------------------------------------------------ config


def test_config_deadband_field() -> None:
    assert FormationSettings().deadband_m == 0.0
    settings = resolve_settings("dual", None, ["formation.deadband_m=0.05"])
    assert settings.formation.deadband_m == 0.05
    assert resolve_settings("single", None, ["formation.deadband_m=10"]).formation.deadband_m == 10.0
    for bad in ("-0.01", "10.5"):
        with pytest.raises(ConfigError, match="formation.deadband_m"):
            resolve_settings("dual", None, [f"formation.deadband_m={bad}"])
