"""DAQP in a workspace set up once (``solve_reusing``) against ``daqp_quadprog`` (set up per call).

The core solves every QP of a run in one set-up workspace; these tests hold it
to the same bits as DAQP's one-shot routine, on QPs of every size the
workspace takes (smaller than it was set up for too), on infeasible ones, in
any order, and after its memory is freed (then it falls back).
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from formation_mpc.core import daqp_c
from formation_mpc.core.condense_kernels import condense_qp
from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms
from formation_mpc.qp.dense import DaqpBuffers
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from problem_factory import random_problem
from test_fast_path import _with_rows


def _condensed(problem) -> tuple:  # noqa: ANN001
    """``problem`` condensed into fresh buffers: ``(qp arrays, sizes)``."""
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(problem.horizon, terms[1].shape[1], terms[5].shape[1])
    n, m_g, _ = condense_qp(kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers())
    return (ws.H, ws.f, ws.A_g, ws.upper, ws.lower), (n, n + m_g, n)


def _both(data: tuple, sizes: tuple, work: np.ndarray) -> tuple:
    """Flag, iterations, solution and multipliers: daqp_quadprog's, then solve_reusing's in ``work``."""
    out = []
    for reuse in (False, True):
        m = sizes[1]
        x, lam = np.full(sizes[0], np.nan), np.full(m, np.nan)
        qp = (*data, np.zeros(m, dtype=np.int32), x, lam)
        problem, result = daqp_c.struct_buffers()
        raw = (problem, result, daqp_c.settings_buffer(1e-9, 1000))
        if reuse:
            flag, iterations = daqp_c.solve_reusing(qp, sizes, raw, work)
        else:
            flag, iterations = daqp_c.quadprog(qp, sizes, raw)
        out.append((flag, iterations, x.copy(), lam.copy()))
    return out[0], out[1]


def _assert_same(one: tuple, other: tuple) -> None:
    assert one[0] == other[0] and one[1] == other[1]
    if one[0] in (1, 2):
        np.testing.assert_array_equal(one[2], other[2])
        np.testing.assert_array_equal(one[3], other[3])


def test_a_set_up_workspace_gives_daqp_quadprogs_bits_on_random_problems_of_every_size() -> None:
    rng = np.random.default_rng(5)
    work = daqp_c.workspace_buffer(80, 240, daqp_c.settings_buffer(1e-9, 1000))
    sizes_seen = set()
    for i in range(60):  # sizes interleaved, so each solve follows one of another size
        horizon = (3, 5, 10, 20)[i % 4]
        problem = random_problem(rng, horizon)
        if i % 3 == 0:
            problem = _with_rows(problem, rng, 2)  # inequality slacks: more variables and rows
        data, sizes = _condensed(problem)
        sizes_seen.add(sizes)
        _assert_same(*_both(data, sizes, work))
    assert len(sizes_seen) >= 6


def test_a_set_up_workspace_reports_an_infeasible_problem_and_then_solves_the_next() -> None:
    rng = np.random.default_rng(2)
    work = daqp_c.workspace_buffer(10, 20, daqp_c.settings_buffer(1e-9, 1000))
    bad = random_problem(rng, 5)
    bad.bounds.v_min = 10.0  # above v_max
    quadprog, reused = _both(*_condensed(bad), work)
    assert quadprog[0] < 0 and reused[0] == quadprog[0]
    _assert_same(*_both(*_condensed(random_problem(rng, 5)), work))


def test_logged_qps_of_a_run_solve_to_the_same_bits_in_the_runs_workspace() -> None:
    sim = Simulation(build_scenario(resolve_settings("dual", None, []), "curved"), duration_s=2.0)
    for controller in sim.controllers:
        controller.keep_problems = True
    sim.run()
    problems = [p for c in sim.controllers for p in c.problems]
    assert len(problems) > 50
    terms = kernel_terms(problems[0])
    work = DaqpBuffers.for_workspace(DenseWorkspace.for_sizes(5, terms[1].shape[1], 4), 1e-9, 1000).work
    for problem in problems:
        _assert_same(*_both(*_condensed(problem), work))


def test_a_qp_larger_than_the_workspace_or_one_after_its_release_goes_to_daqp_quadprog() -> None:
    rng = np.random.default_rng(9)
    data, sizes = _condensed(random_problem(rng, 10))  # 20 variables, 40 constraints
    small = daqp_c.workspace_buffer(10, 20, daqp_c.settings_buffer(1e-9, 1000))
    _assert_same(*_both(data, sizes, small))
    work = daqp_c.workspace_buffer(20, 40, daqp_c.settings_buffer(1e-9, 1000))
    assert work[daqp_c._W_CAPACITY] == 20
    words = np.frombuffer(work.base, dtype=np.int64)
    del work
    gc.collect()
    assert words[daqp_c._W_CAPACITY] == 0  # freed with the array: a kernel still holding it falls back
    _assert_same(*_both(data, sizes, words))


def _solved_in(data: tuple, sizes: tuple, words: np.ndarray) -> bool:
    """Solve through ``solve_reusing`` with fresh structs; whether DAQP's workspace in ``words`` took the QP
    (``daqp_update_ldp`` points its first word, ``DAQPWorkspace.qp``, cleared here, at the problem struct)."""
    problem, result = daqp_c.struct_buffers()
    raw = (problem, result, daqp_c.settings_buffer(1e-9, 1000))
    m = sizes[1]
    x = np.zeros(sizes[0])
    words[0] = 0  # DAQPWorkspace.qp, which every update sets
    flag, _ = daqp_c.solve_reusing((*data, np.zeros(m, dtype=np.int32), x, np.zeros(m)), sizes, raw, words)
    want = _both(data, sizes, daqp_c.workspace_buffer(sizes[0], m, daqp_c.settings_buffer(1e-9, 1000)))[0]
    assert flag == want[0] == 1 and np.array_equal(x, want[2])
    return int(words[0]) == problem.ctypes.data


def test_a_copy_of_the_workspace_words_or_a_qp_with_an_equality_goes_to_daqp_quadprog() -> None:
    import copy
    import pickle

    data, sizes = _condensed(random_problem(np.random.default_rng(4), 5))
    work = daqp_c.workspace_buffer(10, 20, daqp_c.settings_buffer(1e-9, 1000))
    assert _solved_in(data, sizes, work)
    for words in (copy.deepcopy(work), pickle.loads(pickle.dumps(work))):
        assert not _solved_in(data, sizes, words)  # its pointers are the original's: never used
    upper, lower = data[3].copy(), data[4].copy()
    n = sizes[0]
    solution = _both(data, sizes, work)[0][2]
    lower[n + 1] = upper[n + 1] = data[2][n : 2 * n] @ solution  # a speed row pinned where it is: an equality
    assert not _solved_in((*data[:3], upper, lower), sizes, work)
    assert _solved_in(data, sizes, work)


def test_a_workspace_of_impossible_sizes_is_refused() -> None:
    with pytest.raises(ValueError, match="m >= n"):
        daqp_c.workspace_buffer(4, 2, daqp_c.settings_buffer(1e-9, 1000))  # fewer constraints than bounds


def test_a_least_distance_workspace_refuses_a_copy_a_released_one_and_a_problem_too_large() -> None:
    import copy
    import pickle

    settings = daqp_c.settings_buffer(1e-9, 1000)
    raw = (*daqp_c.struct_buffers(), settings)
    M = np.array([[1.0, 1.0], [1.0, 0.0]])  # min 0.5 |z|^2, z0 + z1 >= 1, z0 <= 0.2: z = (0.2, 0.8)
    upper, lower = np.array([1e30, 0.2]), np.array([1.0, -1e30])

    def solve(words: np.ndarray, n: int = 2) -> tuple[int, np.ndarray]:
        z = np.full(n, np.nan)
        flag, _ = daqp_c.solve_least_distance(
            (M.ravel(), upper, lower, np.zeros(2, dtype=np.int32), z, np.zeros(2)), (n, 2), raw, words
        )
        return flag, z

    work = daqp_c.workspace_buffer(2, 2, settings, least_distance=True)
    flag, z = solve(work)
    assert flag == 1 and np.allclose(z, [0.2, 0.8], rtol=0, atol=1e-12)
    refused = daqp_c.NO_LEAST_DISTANCE_WORKSPACE
    for words in (copy.deepcopy(work), pickle.loads(pickle.dumps(work))):
        flag, z = solve(words)
        assert flag == refused and np.isnan(z).all()  # nothing solved, nothing written
    assert solve(work, n=3)[0] == refused  # more variables than it was set up for
    words = np.frombuffer(work.base, dtype=np.int64)
    del work
    gc.collect()
    assert solve(words)[0] == refused
