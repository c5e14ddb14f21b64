"""One QP, condensed and solved in compiled code: :func:`condense_qp` then DAQP's C solve.

This is what the dense backend does for one problem, as one compiled
function that the compiled controller loop (:mod:`formation_mpc.core.robot_step`)
calls too. ``solver = (sense, x, lam, problem, result, settings, work, least_distance)`` holds
DAQP's buffers, its set-up workspace (:func:`~formation_mpc.core.daqp_c.solve_reusing`) and the
buffers of the QP's least-distance form (:class:`formation_mpc.qp.dense.DaqpBuffers`).
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.condense_kernels import condense_qp
from formation_mpc.core.daqp_c import solve_least_distance, solve_reusing, warm_start_sense
from formation_mpc.core.jit import njit_borrowing, njit_inline
from formation_mpc.core.ldp_kernel import CONDITION_LIMIT, least_distance_form

UNSUPPORTED_DYNAMICS = -101
""":func:`solve_qp`'s flag for dynamics without the unicycle's structure (:func:`condense_qp` refuses
them)."""
NOT_FORMED = -103
""":func:`_through_least_distance`'s flag for a QP it leaves to DAQP's own setup (nothing solved)."""
_MARGIN = 1e-6  # a row whose range over the box stays this far inside its bounds cannot bind (rows' units)


@njit_inline
def _row_span(A_g: np.ndarray, bounds: tuple, start: int, columns: tuple) -> tuple[float, float]:
    """The range ``(high, low)`` of the row at ``A_g[start:]`` over the box ``bounds = (upper, lower)``,
    summed over the ``count`` columns ``first, first + step, ...`` of ``columns = (first, count, step)``,
    in order (a zero entry adds nothing)."""
    upper, lower = bounds
    first, count, step = columns
    high = 0.0
    low = 0.0
    for q in range(count):
        c = first + q * step
        a = A_g[start + c]
        if a > 0.0:
            high += a * upper[c]
            low += a * lower[c]
        elif a < 0.0:
            high += a * lower[c]
            low += a * upper[c]
    return high, low


@njit_inline
def drop_rows_that_cannot_bind(qp: tuple, n: int, m_g: int, horizon: int = 0) -> int:
    """Remove from ``qp = (A_g, upper, lower)`` the general rows no point within the simple bounds violates.

    Row ``r`` stays when its range over the box of the simple bounds,
    ``[sum min(a l, a u), sum max(a l, a u)]``, comes within :data:`_MARGIN` of
    its own bounds; the rows kept move up in order. Such a
    row never constrains the solution, so the QP's optimum is unchanged; at the
    paper's speeds most speed rows are of this kind (``a_max`` keeps a horizon's
    speed inside ``[v_min, v_max]`` from cruise). Returns the rows kept.

    With ``horizon = T > 0`` the first ``2T`` rows are :func:`condense_qp`'s speed and yaw-rate
    rows, whose entries are zero but in the columns ``2j``, ``j <= k`` (speed row ``k``) and
    ``2k - 1``, ``2k + 1`` (yaw-rate row ``k``): only those are summed (a zero adds nothing, so the
    sums are the same).
    """
    A_g, upper, lower = qp
    kept = 0
    for r in range(m_g):
        if r < horizon:  # speed row r
            high, low = _row_span(A_g, (upper, lower), r * n, (0, r + 1, 2))
        elif r < 2 * horizon:  # yaw-rate row r - T
            columns = (2 * (r - horizon) - 1, 2, 2) if r > horizon else (1, 1, 2)
            high, low = _row_span(A_g, (upper, lower), r * n, columns)
        else:
            high, low = _row_span(A_g, (upper, lower), r * n, (0, n, 1))
        if high < upper[n + r] - _MARGIN and low > lower[n + r] + _MARGIN:
            continue
        if kept != r:
            for c in range(n):
                A_g[kept * n + c] = A_g[r * n + c]
            upper[n + kept] = upper[n + r]
            lower[n + kept] = lower[n + r]
        kept += 1
    return kept


@njit_inline
def _unconstrained_feasible(d_upper: np.ndarray, d_lower: np.ndarray, m: int, tolerance: float) -> bool:
    """Whether ``z = 0`` meets every shifted bound ``d_lower <= 0 <= d_upper`` to ``tolerance``
    (DAQP's primal check of the unconstrained optimum)."""
    for i in range(m):
        if d_upper[i] < -tolerance or d_lower[i] > tolerance:
            return False
    return True


@njit_borrowing
def _through_least_distance(qp: tuple, sizes: tuple, solver: tuple) -> tuple[int, int]:
    """:func:`solve_condensed`'s least-distance way: the form, the unconstrained optimum when it is feasible,
    else DAQP on the form from the last working set. Returns DAQP's exit flag and iterations, or
    ``(NOT_FORMED, 0)`` when the QP is left to DAQP's own setup (larger than the buffers, with equal
    bounds, ill-conditioned, or not solved; nothing written to ``x``). Not inlined: only QPs large
    enough for the form call it."""
    H, f, A_g, upper, lower, sense, x, lam = qp
    n, m_g = sizes
    m = n + m_g
    R, M, d_upper, d_lower, v, x_unc, scratch, z, ldp_work, limits, warm = solver[7]
    if n * n > R.size or m * n > M.size or m > d_upper.size:
        return NOT_FORMED, 0
    for i in range(m):
        if upper[i] == lower[i]:
            return NOT_FORMED, 0
    ldp = (R, M, d_upper, d_lower, v, x_unc, scratch)
    condition = least_distance_form((H, f, A_g, upper, lower), (n, m_g), ldp)
    if not 0.0 < condition <= CONDITION_LIMIT:
        return NOT_FORMED, 0
    if _unconstrained_feasible(d_upper, d_lower, m, limits[0]):
        for i in range(n):
            x[i] = x_unc[i]
        for i in range(m):
            lam[i] = 0.0
        warm[0], warm[1] = n, m
        return 1, 1
    # the working set of the QP solved before (this robot's previous iterate, as a rule): its bounds
    # when it had as many variables, its general rows too when it had as many rows
    same_rows = m if warm[1] == m else n
    warm_start_sense(lam, sense, same_rows if warm[0] == n else 0, m)
    raw = (solver[3], solver[4], solver[5])
    flag, iterations = solve_least_distance((M, d_upper, d_lower, sense, z, lam), (n, m), raw, ldp_work)
    if flag != 1 and flag != 2:
        return NOT_FORMED, 0  # no workspace for it, or a failure: DAQP's own setup, which regularizes
    for i in range(n):  # x = x_unc + U z, U in M's first n rows
        total = x_unc[i]
        for j in range(i, n):
            total += M[i * n + j] * z[j]
        x[i] = total
    warm[0], warm[1] = n, m
    return flag, iterations


@njit_inline
def solve_condensed(qp: tuple, sizes: tuple, solver: tuple) -> tuple[int, int]:
    """Solve the condensed ``qp = (H, f, A_g, upper, lower, sense, x, lam)`` (``sizes = (n, m_g)``) with DAQP.

    The least-distance form is built here (:func:`~formation_mpc.core.ldp_kernel.least_distance_form`)
    and DAQP solves it (:func:`~formation_mpc.core.daqp_c.solve_least_distance`), starting from the
    working set of the QP solved before in the same buffers; the unconstrained optimum, when it is
    feasible, is the solution without a call. These go to DAQP's own setup and solve instead
    (:func:`~formation_mpc.core.daqp_c.solve_reusing`), which regularizes and refines: a QP of fewer
    variables than the buffers' ``least_distance_from``
    (:data:`~formation_mpc.core.ldp_kernel.MIN_VARIABLES`), one with equal bounds, one whose ``H`` has
    a pivot too small or ``max H_ii * max (H^-1)_ii`` above
    :data:`~formation_mpc.core.ldp_kernel.CONDITION_LIMIT`, one larger than the buffers, and one whose
    least-distance form DAQP does not solve. Returns DAQP's exit flag and iterations; the solution is
    in ``x``.
    """
    n, m_g = sizes
    least = solver[7]
    if n >= least[9][1]:
        flag, iterations = _through_least_distance(qp, sizes, solver)
        if flag != NOT_FORMED:
            return flag, iterations
    flag, iterations = solve_reusing(qp, (n, n + m_g, n), (solver[3], solver[4], solver[5]), solver[6])
    solved = flag == 1 or flag == 2
    least[10][0], least[10][1] = (n, n + m_g) if solved else (0, 0)
    return flag, iterations


@njit_inline
def solve_qp(dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple, solver: tuple) -> tuple[int, int, int]:
    """Condense the problem ``(dyn, terms, params)`` into ``ws`` and solve it with DAQP.

    Returns
    -------
    (int, int, int)
        DAQP's exit flag (``1`` or ``2`` optimal; ``-100`` when the solution is
        not finite; :data:`UNSUPPORTED_DYNAMICS` when nothing was solved), the
        number of variables ``n`` (the inputs are ``solver[1][:2T]``) and DAQP's
        iterations.
    """
    G = ws[0]
    H, f, A_g, upper, lower = ws[1], ws[2], ws[3], ws[4], ws[5]
    sense, x, lam = solver[0], solver[1], solver[2]
    n, m_g, _constant = condense_qp(dyn, terms, params, ws)
    if n < 0:  # dynamics the compiled condensing does not take
        return UNSUPPORTED_DYNAMICS, 0, 0
    m_g = drop_rows_that_cannot_bind((A_g, upper, lower), n, m_g, dyn[0].shape[0])
    flag, iterations = solve_condensed((H, f, A_g, upper, lower, sense, x, lam), (n, m_g), solver)
    if flag == 1 or flag == 2:
        for i in range(2 * G.shape[0]):
            if not math.isfinite(x[i]):
                return -100, n, iterations
    return flag, n, iterations
