"""A QP's least-distance form, built in compiled code for DAQP to solve.

DAQP solves ``min 0.5 x'Hx + f'x`` s.t. ``lower <= [x; A x] <= upper`` by
turning it into a least-distance problem (LDP). With ``H = R'R`` (``R`` upper
triangular), ``U = R^-1``, ``v = U'f`` and ``x = U (z - v)``::

    min 0.5 |z|^2   s.t.   lower + M v <= M z <= upper + M v,   M = [U; A U]

(the cost differs by the constant ``0.5 |v|^2``; the multipliers of ``M``'s rows
are those of the QP's rows). DAQP forms ``R``, ``U`` and ``M`` with scalar C
loops; at horizon 20 that setup is about 60% of its time. These kernels form the
same LDP with loops that the compiler vectorizes, and use the problem's
structure:

- ``R`` and ``U`` are formed row by row, four earlier rows per sweep
  (:func:`cholesky_upper`, :func:`invert_upper`);
- trailing variables that ``H`` leaves uncoupled (the soft inequality rows'
  slacks: a diagonal block) are factored as the diagonal they are
  (:func:`coupled_size`);
- a general row that differs from the row before in fewer entries than it has
  (a speed row is the one before plus one acceleration) is formed from that
  row's ``M`` (:func:`least_distance_form`);
- ``M v`` is ``-A x_unc``, with ``x_unc = -U v`` the unconstrained optimum, so
  the bounds take one product per entry of ``A``; the unconstrained optimum is
  feasible exactly when every shifted bound contains 0.

:mod:`formation_mpc.core.daqp_c` hands the LDP to DAQP (``solve_least_distance``);
``tests/test_ldp_kernel.py`` checks every part against numpy's Cholesky factor
and inverse, and the solutions against ``daqp.solve`` on the QP itself.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.jit import njit_inline

_U64 = np.uint64  # loop bounds of unsigned type let the compiler drop the negative-index check and vectorize
PIVOT_TOL = 1e-11
"""A pivot of ``H`` at or below this fails :func:`cholesky_upper` (DAQP's ``zero_tol``)."""
MIN_VARIABLES = 21
"""The fewest variables for which the LDP is formed here; smaller QPs, among them those of the paper's
horizons 5 and 10 without slacks (10 and 20 variables), go to DAQP's own setup. Mean time per QP of dual
curved, all of a run's QPs replayed in order in a compiled loop, DAQP's own setup / this form, medians of 5
alternations (``benchmarks/ldp_crossover.py``, 2026-12-24): 10 variables (T = 5) 1.49 / 1.70 us, 16: 2.95 /
2.82, 20: 4.31 / 3.95, 24: 7.68 / 5.90, 30: 12.4 / 8.5, 40: 24.4 / 14.5, 60: 62.3 / 30.5. At 20 the gain is
within what two runs of the script differ by (another gave 3.65 / 3.59), and DAQP's own setup keeps those
runs' results bit for bit what they were (``benchmarks/compare_logs.py``)."""
CONDITION_LIMIT = 1e5
"""The largest ``max H_ii * max (H^-1)_ii`` (a lower bound on ``cond(H)``) for which the LDP is formed here.
DAQP refines solutions above ``1e6`` and regularizes a nearly singular ``H``: those go to DAQP's own setup."""


@njit_inline
def coupled_size(H: np.ndarray, n: int) -> int:
    """The number ``p`` of leading variables of the ``n x n`` row-major ``H`` past which ``H`` is diagonal:
    ``H[i, j] = 0`` for every ``i != j`` with ``j >= p`` (the last ``n - p`` variables are uncoupled)."""
    p = n
    while p > 0:
        j = p - 1
        for i in range(j):
            if H[i * n + j] != 0.0:
                return p
        p -= 1
    return 0


@njit_inline
def cholesky_upper(H: np.ndarray, R: np.ndarray, n: int, p: int) -> float:
    """``R`` (row-major, stride ``n``, upper triangle written), ``H = R'R``, for ``H`` diagonal past ``p``.

    Row ``i`` is ``H[i, i:p]`` less the products of the rows above, four rows per
    sweep, over ``R[i, i]``. Returns the ratio of the largest to the smallest
    pivot (``R[i, i]^2``), or ``-1`` when a pivot is not above :data:`PIVOT_TOL`
    (``R`` is then partly written).
    """
    low = math.inf
    high = 0.0
    for i in range(n):
        base = _U64(i * n + i)
        width = _U64(p - i) if i < p else _U64(1)
        for j in range(width):
            R[base + j] = H[base + j]
        k = 0 if i < p else i  # a row past p is its pivot alone
        while k + 4 <= i:
            b0 = _U64(k * n + i)
            b1, b2, b3 = b0 + _U64(n), b0 + _U64(2 * n), b0 + _U64(3 * n)
            c0, c1, c2, c3 = R[b0], R[b1], R[b2], R[b3]
            if c0 != 0.0 or c1 != 0.0 or c2 != 0.0 or c3 != 0.0:
                for j in range(width):
                    R[base + j] -= c0 * R[b0 + j] + c1 * R[b1 + j] + c2 * R[b2 + j] + c3 * R[b3 + j]
            k += 4
        while k < i:
            b0 = _U64(k * n + i)
            c0 = R[b0]
            for j in range(width):
                R[base + j] -= c0 * R[b0 + j]
            k += 1
        pivot = R[base]
        if not pivot > PIVOT_TOL:
            return -1.0
        low = min(low, pivot)
        high = max(high, pivot)
        root = math.sqrt(pivot)
        R[base] = root
        for j in range(_U64(1), width):
            R[base + j] /= root
    return high / low


@njit_inline
def invert_upper(R: np.ndarray, U: np.ndarray, n: int, p: int) -> None:
    """``U = R^-1`` (row-major, stride ``n``, every entry written), for ``R`` from :func:`cholesky_upper`.

    Bottom row first: ``U[i, j] = -sum_{i < k <= j} R[i, k] U[k, j] / R[i, i]``,
    four rows ``k`` per sweep; rows and columns past ``p`` are diagonal.
    """
    for i in range(n - 1, -1, -1):
        row = i * n
        for j in range(_U64(row), _U64(row + n)):
            U[j] = 0.0
        d = 1.0 / R[row + i]
        U[row + i] = d
        if i >= p:
            continue
        k = i + 1
        while k + 4 <= p:
            c0, c1, c2, c3 = R[row + k], R[row + k + 1], R[row + k + 2], R[row + k + 3]
            top = k * n  # U's row k
            U[row + k] += c0 * U[top + k]
            U[row + k + 1] += c0 * U[top + k + 1] + c1 * U[top + n + k + 1]
            U[row + k + 2] += c0 * U[top + k + 2] + c1 * U[top + n + k + 2] + c2 * U[top + 2 * n + k + 2]
            b = _U64(row + k + 3)
            b0 = _U64(top + k + 3)
            b1, b2, b3 = b0 + _U64(n), b0 + _U64(2 * n), b0 + _U64(3 * n)
            for j in range(_U64(p - k - 3)):
                U[b + j] += c0 * U[b0 + j] + c1 * U[b1 + j] + c2 * U[b2 + j] + c3 * U[b3 + j]
            k += 4
        while k < p:
            c0 = R[row + k]
            b, b0 = _U64(row + k), _U64(k * n + k)
            for j in range(_U64(p - k)):
                U[b + j] += c0 * U[b0 + j]
            k += 1
        for j in range(_U64(row + i + 1), _U64(row + p)):
            U[j] *= -d


@njit_inline
def _add_rows(M: np.ndarray, target: int, coefficients: tuple, U: np.ndarray, sizes: tuple) -> float:
    """``M[target] += sum_c a_c U[c]`` over the nonzero ``a_c = weights[start + c]`` (``coefficients =
    (weights, start, x)``); returns ``sum_c a_c x[c]``. ``sizes = (n, p)``: ``U``'s row ``c`` is zero before
    ``c`` and, for ``c >= p``, after ``c``."""
    weights, start, x = coefficients
    n, p = sizes
    total = 0.0
    for c in range(n):
        a = weights[start + c]
        if a != 0.0:
            total += a * x[c]
            b, b0 = _U64(target + c), _U64(c * n + c)
            for j in range(_U64(p - c) if c < p else _U64(1)):
                M[b + j] += a * U[b0 + j]
    return total


@njit_inline
def _general_rows(qp: tuple, sizes: tuple, ldp: tuple) -> None:
    """``M``'s rows ``n ..`` (``A U``) and their shifted bounds, each row from the one before when the two
    differ in fewer entries than the row has (``sizes = (n, m_g, p)``)."""
    A, upper, lower = qp[2], qp[3], qp[4]
    n, m_g, p = sizes
    M, d_upper, d_lower, x_unc = ldp[1], ldp[2], ldp[3], ldp[5]
    U = M  # M's first n rows are U
    value = 0.0  # the row's product with x_unc
    for r in range(m_g):
        row, a_row = (n + r) * n, r * n
        changed = 0
        present = 0
        if r > 0:
            for c in range(n):
                present += A[a_row + c] != 0.0
                changed += A[a_row + c] != A[a_row - n + c]
        if r > 0 and changed < present:
            for j in range(_U64(row), _U64(row + n)):
                M[j] = M[j - _U64(n)]
            delta = ldp[6]  # scratch: this row less the row before
            for c in range(n):
                delta[c] = A[a_row + c] - A[a_row - n + c]
            value += _add_rows(M, row, (delta, 0, x_unc), U, (n, p))  # the row before's, and the change
        else:
            for j in range(_U64(row), _U64(row + n)):
                M[j] = 0.0
            value = _add_rows(M, row, (A, a_row, x_unc), U, (n, p))
        d_upper[n + r] = upper[n + r] - value
        d_lower[n + r] = lower[n + r] - value


@njit_inline
def least_distance_form(qp: tuple, sizes: tuple, ldp: tuple) -> float:
    """Form the LDP of ``qp = (H, f, A, upper, lower)`` (row-major; ``sizes = (n, m_g)``: ``n`` variables,
    each with its bounds, then ``m_g`` rows of ``A``) into ``ldp = (R, M, d_upper, d_lower, v, x_unc,
    scratch)``: ``M`` (``(n + m_g) x n``, row-major) and the shifted bounds ``d`` of the constraints
    ``d_lower <= M z <= d_upper``, ``v = U'f`` and the unconstrained optimum ``x_unc = -H^-1 f``.

    Returns ``max H_ii * max (H^-1)_ii`` (at least 1; a lower bound on ``cond(H)``), or ``-1`` when ``H`` has
    a pivot not above :data:`PIVOT_TOL` (then the LDP is not formed). The solution is ``x = x_unc + U z``.
    """
    H, f, upper, lower = qp[0], qp[1], qp[3], qp[4]
    n, m_g = sizes
    R, M, d_upper, d_lower, v, x_unc = ldp[0], ldp[1], ldp[2], ldp[3], ldp[4], ldp[5]
    p = coupled_size(H, n)
    if cholesky_upper(H, R, n, p) < 0.0:
        return -1.0
    invert_upper(R, M, n, p)  # U in M's first n rows
    for j in range(n):
        v[j] = 0.0
    for i in range(n):
        if f[i] != 0.0:
            b, b0 = _U64(i), _U64(i * n + i)
            for j in range(_U64(n - i)):
                v[b + j] += f[i] * M[b0 + j]
    h_max = 0.0
    hinv_max = 0.0
    for i in range(n):
        total = 0.0
        norm = 0.0
        for j in range(i, n):
            total += M[i * n + j] * v[j]
            norm += M[i * n + j] * M[i * n + j]
        x_unc[i] = -total
        d_upper[i] = upper[i] + total
        d_lower[i] = lower[i] + total
        h_max = max(h_max, H[i * n + i])
        hinv_max = max(hinv_max, norm)
    _general_rows(qp, (n, m_g, p), ldp)
    return h_max * hinv_max
