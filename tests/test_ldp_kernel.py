"""The least-distance form built in compiled code (``core/ldp_kernel.py``) and the solve through it.

Each part against numpy: the Cholesky factor (``numpy.linalg.cholesky``), its
inverse (``numpy.linalg.inv``), ``M = [U; A U]``, ``v = U'f``, the unconstrained
optimum and the shifted bounds. The solve (``qp_kernel.solve_condensed``: the
form, DAQP on it, warm-started from the QP before) against ``daqp.solve`` on the
QP itself, cold, on condensed MPC problems of several horizons with and without
inequality slacks, on a sequence sharing one set of buffers, and on the QPs that
must go to DAQP's own setup (few variables, equal bounds, an ill-conditioned or
singular ``H``, an infeasible QP).
"""

from __future__ import annotations

from types import SimpleNamespace

import daqp
import numpy as np
import pytest

from formation_mpc.core import ldp_kernel
from formation_mpc.core.qp_kernel import solve_condensed
from formation_mpc.qp.dense import DaqpBuffers
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from problem_factory import random_problem
from test_daqp_workspace import _condensed
from test_fast_path import _with_rows


def _spd(rng: np.random.Generator, n: int, uncoupled: int = 0) -> np.ndarray:
    """A random symmetric positive-definite ``n x n`` matrix whose last ``uncoupled`` variables are a
    diagonal block of their own."""
    p = n - uncoupled
    G = rng.normal(size=(p, p))
    H = np.zeros((n, n))
    H[:p, :p] = G @ G.T + p * np.eye(p)
    H[p:, p:] = np.diag(rng.uniform(0.5, 3.0, uncoupled))
    return H


SIZES = [(1, 0), (3, 0), (7, 0), (21, 0), (40, 0), (45, 5), (12, 12), (9, 4)]  # (variables, uncoupled ones)


@pytest.mark.parametrize(("n", "uncoupled"), SIZES)
def test_cholesky_and_inverse_are_numpys(n: int, uncoupled: int) -> None:
    rng = np.random.default_rng(n + 100 * uncoupled)
    H = _spd(rng, n, uncoupled)
    p = ldp_kernel.coupled_size(H.ravel(), n)
    off_diagonal = [j for j in range(n) if np.any(H[:j, j] != 0)]
    assert p == (max(off_diagonal) + 1 if off_diagonal else 0)
    R = np.full(n * n, np.nan)
    ratio = ldp_kernel.cholesky_upper(H.ravel(), R, n, p)
    want = np.linalg.cholesky(H).T
    got = np.triu(np.nan_to_num(R.reshape(n, n)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    pivots = np.diag(want) ** 2
    assert ratio == pytest.approx(pivots.max() / pivots.min(), rel=1e-12)
    U = np.full(n * n, np.nan)
    ldp_kernel.invert_upper(R, U, n, p)
    inverse = np.linalg.inv(want)
    np.testing.assert_allclose(U.reshape(n, n), inverse, rtol=0, atol=1e-12 * np.abs(inverse).max())


def test_coupled_size_finds_the_diagonal_tail_and_only_that() -> None:
    H = _spd(np.random.default_rng(1), 10, 3)
    assert ldp_kernel.coupled_size(H.ravel(), 10) == 7
    H[2, 8] = H[8, 2] = 0.1  # the tail's first column coupled to a leading variable
    assert ldp_kernel.coupled_size(H.ravel(), 10) == 9
    assert ldp_kernel.coupled_size(np.eye(4).ravel(), 4) == 0


def test_a_pivot_too_small_fails_the_factor() -> None:
    H = np.array([[1.0, 1.0], [1.0, 1.0]])  # singular
    assert ldp_kernel.cholesky_upper(H.ravel(), np.zeros(4), 2, 2) == -1.0
    H = np.array([[1.0, 2.0], [2.0, 1.0]])  # indefinite
    assert ldp_kernel.cholesky_upper(H.ravel(), np.zeros(4), 2, 2) == -1.0


def _ldp_buffers(n: int, m: int) -> tuple:
    vectors = (np.zeros(n) for _ in range(3))
    return (np.zeros(n * n), np.full(m * n, np.nan), np.zeros(m), np.zeros(m), *vectors)


def test_the_least_distance_form_is_the_definition() -> None:
    rng = np.random.default_rng(7)
    n, m_g = 24, 10
    H = _spd(rng, n, 4)
    f = rng.normal(size=n)
    A = rng.normal(size=(m_g, n)) * (rng.uniform(size=(m_g, n)) < 0.4)
    # running sums, as the speed rows: each row the one before plus terms
    A[3] = 0.05 * (np.arange(n) % 2 == 0) * (np.arange(n) < 10)
    A[4] = 0.05 * (np.arange(n) % 2 == 0) * (np.arange(n) < 14)
    A[5] = A[4] + 0.05 * (np.arange(n) == 14)
    A[6] = 0.0  # an empty row
    A[8] = A[7]  # the row before with one entry removed and one changed: formed from it too
    nonzero = np.flatnonzero(A[7])
    assert nonzero.size >= 4
    A[8, nonzero[0]] = 0.0
    A[8, nonzero[2]] *= 2.0
    upper, lower = rng.uniform(0.5, 2.0, n + m_g), -rng.uniform(0.5, 2.0, n + m_g)
    ldp = _ldp_buffers(n, n + m_g)
    condition = ldp_kernel.least_distance_form((H.ravel(), f, A.ravel(), upper, lower), (n, m_g), ldp)
    U = np.linalg.inv(np.linalg.cholesky(H).T)
    M = np.vstack([U, A @ U])
    v = U.T @ f
    x_unc = -np.linalg.solve(H, f)
    tol = 1e-11
    np.testing.assert_allclose(ldp[1].reshape(n + m_g, n), M, rtol=0, atol=tol)
    np.testing.assert_allclose(ldp[4], v, rtol=0, atol=tol)
    np.testing.assert_allclose(ldp[5], x_unc, rtol=0, atol=tol)
    np.testing.assert_allclose(ldp[2], upper + M @ v, rtol=0, atol=tol)
    np.testing.assert_allclose(ldp[3], lower + M @ v, rtol=0, atol=tol)
    assert condition == pytest.approx(np.diag(H).max() * np.diag(np.linalg.inv(H)).max(), rel=1e-10)


def _solver(size: int, rows: int) -> DaqpBuffers:
    return DaqpBuffers.for_workspace(SimpleNamespace(f=np.zeros(size), upper=np.zeros(rows)), 1e-9, 1000)


def _reference(data: tuple, sizes: tuple) -> tuple:
    """``daqp.solve`` on the QP itself, cold: ``(flag, x)``."""
    H, f, A, upper, lower = data
    n, m, _ms = sizes
    x, _fval, flag, _info = daqp.solve(
        H[: n * n].reshape(n, n), f[:n], A[: (m - n) * n].reshape(m - n, n), upper[:m], lower[:m],
        np.zeros(m, dtype=np.int32),
    )
    return flag, x


def _solve(buffers: DaqpBuffers, data: tuple, sizes: tuple) -> tuple:
    n, m, _ms = sizes
    H, f, A, upper, lower = (a.copy() for a in data)
    flag, _iterations = solve_condensed(
        (H, f, A, upper, lower, buffers.sense, buffers.x, buffers.lam), (n, m - n), buffers.as_tuple()
    )
    return flag, buffers.x[:n].copy()


def test_the_solve_through_the_least_distance_form_is_daqps_on_mpc_problems_in_one_set_of_buffers() -> None:
    rng = np.random.default_rng(11)
    buffers = _solver(200, 500)  # the largest: horizon 30 with 3 rows a stage (120 variables)
    formed = 0
    for i in range(48):  # interleaved sizes: each solve warm-starts from a QP of another size or rows
        horizon = (12, 20, 20, 30)[i % 4]
        problem = random_problem(rng, horizon)
        if i % 3 == 0:
            problem = _with_rows(problem, rng, 3)
        data, sizes = _condensed(problem)
        for _ in range(2):  # the same QP again: warm-started from its own working set
            flag, x = _solve(buffers, data, sizes)
            want_flag, want = _reference(data, sizes)
            assert flag == want_flag
            np.testing.assert_allclose(x, want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()))
        formed += sizes[0] >= ldp_kernel.MIN_VARIABLES
    assert formed >= 40


def test_the_qps_of_a_horizon_20_run_are_solved_as_daqp_solves_them() -> None:
    settings = resolve_settings("dual", None, ["mpc.horizon=20"])
    sim = Simulation(build_scenario(settings, "straight"))
    for c in sim.controllers:
        c.keep_problems = True
    for _ in range(40):
        sim.step()
    problems = [p for c in sim.controllers for p in c.problems]
    buffers = _solver(120, 300)
    active = formed = 0
    for problem in problems[::3]:
        data, sizes = _condensed(problem)
        assert sizes[0] <= 120 and sizes[1] <= 300
        n, m = sizes[0], sizes[1]
        condition = ldp_kernel.least_distance_form(data, (n, m - n), _ldp_buffers(n, m))
        formed += 0.0 < condition <= ldp_kernel.CONDITION_LIMIT
        flag, x = _solve(buffers, data, sizes)
        want_flag, want = _reference(data, sizes)
        assert flag == want_flag == 1
        np.testing.assert_allclose(x, want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()))
        active += np.any(buffers.lam[: sizes[1]] != 0)
    assert active > 0  # constrained QPs among them, not only unconstrained optima
    assert formed == len(problems[::3])  # every one through the least-distance form


def _box_qp(H: np.ndarray, f: np.ndarray, bound: float) -> tuple:
    n = H.shape[0]
    return (H.ravel().copy(), f.copy(), np.zeros(1), np.full(n, bound), np.full(n, -bound)), (n, n, n)


CASES = ["few variables", "equal bounds", "ill-conditioned", "singular", "infeasible"]


@pytest.mark.parametrize("case", CASES)
def test_qps_the_form_does_not_take_are_solved_by_daqps_own_setup(case: str) -> None:
    rng = np.random.default_rng(3)
    n = 6 if case == "few variables" else 30
    H = _spd(rng, n)
    f = rng.normal(size=n) * 50.0
    data, sizes = _box_qp(H, f, 1.0)
    if case == "equal bounds":
        data[3][4] = data[4][4] = 0.25
    if case == "ill-conditioned":
        H[0, :] *= 1e4
        H[:, 0] *= 1e4
        data = (H.ravel().copy(), *data[1:])
    if case == "singular":
        H[:, -1] = H[:, 0]
        H[-1, :] = H[0, :]
        data = (H.ravel().copy(), *data[1:])
    if case == "infeasible":
        data[3][2], data[4][2] = -1.0, 1.0  # upper below lower
    if case == "ill-conditioned":
        assert ldp_kernel.least_distance_form(data, (n, 0), _ldp_buffers(n, n)) > ldp_kernel.CONDITION_LIMIT
    flag, x = _solve(_solver(n, n), data, sizes)
    want_flag, want = _reference(data, sizes)
    assert flag == want_flag
    if flag == 1:
        np.testing.assert_allclose(x, want, rtol=0, atol=1e-8 * max(1.0, np.abs(want).max()))
    else:
        assert flag < 0


def test_an_unconstrained_optimum_inside_the_bounds_is_the_solution() -> None:
    rng = np.random.default_rng(4)
    n = 25
    H = _spd(rng, n)
    f = rng.normal(size=n) * 0.01
    data, sizes = _box_qp(H, f, 10.0)
    buffers = _solver(n, n)
    flag, x = _solve(buffers, data, sizes)
    assert flag == 1
    np.testing.assert_allclose(x, -np.linalg.solve(H, f), rtol=0, atol=1e-12)
    assert not np.any(buffers.lam[:n])


def test_the_forms_buffers_hold_up_to_4t_variables_and_larger_qps_go_to_daqps_own_setup() -> None:
    from formation_mpc.qp.condense import DenseWorkspace

    rng = np.random.default_rng(8)
    problem = _with_rows(random_problem(rng, 12), rng, 3)  # 24 inputs and 36 slacks: 60 variables
    data, sizes = _condensed(problem)
    assert sizes[0] == 60
    buffers = DaqpBuffers.for_workspace(DenseWorkspace.for_sizes(12, 4, 3), 1e-9, 1000)
    R, M, d_upper = buffers.least_distance[:3]
    assert R.size == 48 * 48 and d_upper.size == 96 and M.size == 96 * 48  # 4T variables, 8T constraints
    assert buffers.x.size >= 60
    flag, x = _solve(buffers, data, sizes)
    want_flag, want = _reference(data, sizes)
    assert flag == want_flag == 1
    np.testing.assert_allclose(x, want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()))
    assert not np.any(M)  # the form was not built: DAQP's own setup solved it
    assert buffers.least_distance[10][0] == 60  # and the next QP may start from its working set
