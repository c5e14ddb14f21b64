"""Compiled condensing: :func:`formation_mpc.qp.condense.condense` written as loops into buffers.

:func:`condense_qp` builds the same dense QP as the readable
:func:`~formation_mpc.qp.condense.condense` (see that module for the maths:
inputs, then dead-band slacks, then inequality slacks) for the unicycle's
linearized dynamics, exploiting what the readable version leaves to numpy:

* the structure (:func:`is_unicycle`, checked at every call: what
  :func:`formation_mpc.core.model_kernels.linearize_into` and
  ``input_jacobian`` write): ``A``'s rows for the heading and the speed are the
  identity's, so the heading and speed rows of the state map ``G`` are ``B``'s
  entries, read, not computed, and ``G`` (block lower triangular: ``x_{k+1}``
  depends on ``u_0 .. u_k`` only) is built, in part, only for dead-band and
  inequality rows;
* the least-squares rows of one stage fold into one 4 x 4 weight
  ``Q_k = M' W M`` before they meet ``G``;
* the stage sums ``sum_{k >= i}`` of the Hessian's input blocks come from one
  backward recursion ``P_i = Q_i + A_{i+1}' P_{i+1} A_{i+1}`` over ``A``'s eight
  nonzero entries (:func:`_unicycle_backward`: ``O(T^2)`` work instead of
  ``O(T^3)``), and the input block of ``H`` takes ``G``'s position rows as it
  goes, row by row, each entry written once, doubled, into both triangles
  (``2 (x + y)`` is ``2x + 2y`` exactly);
* the input-rate cost is banded.

Everything is written into caller-owned flat buffers in DAQP's layout
(row-major ``H`` (n, n) and general rows ``A`` (m_g, n), simple bounds first),
so a control step allocates nothing here. Dynamics of another structure are
refused (:func:`condense_qp` returns ``n = -1``); the readable
:func:`~formation_mpc.qp.condense.condense` takes any.

The arguments are four tuples (see :func:`condense_qp`):

* ``dyn = (A, B, C, x0, u_prev)``: what changes at every QP;
* ``terms = (rows, targets, weights, deadband, ineq_rows, ineq_upper)``: what
  changes at every step;
* ``params``: ``[r_a, r_w, rd_a, rd_w, a_max, omega_max, v_min, v_max,
  domega_step_max, rho, mu]``, packed once per run (:data:`PARAMS`);
* ``ws = (G, H, f, A_g, upper, lower, slack_rows, stages, work)``: the buffers.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit_inline

NO_BOUND = 1e30
PARAMS = (
    "r_a", "r_omega", "rd_a", "rd_omega", "a_max", "omega_max", "v_min", "v_max", "domega_step_max",
    "inequality_l1", "inequality_quadratic",
)


@njit_inline
def _count_deadband(weights: np.ndarray, deadband: np.ndarray, slack_rows: np.ndarray) -> int:
    """Fill ``slack_rows`` with the flat index of every row with ``b > 0`` and ``w > 0``; their number."""
    horizon, m = weights.shape
    n_z = 0
    for k in range(horizon):
        for j in range(m):
            if deadband[k, j] > 0.0 and weights[k, j] > 0.0:
                slack_rows[n_z] = k * m + j
                n_z += 1
    return n_z


@njit_inline
def _add_row(w: float, row: tuple, i: int, e: float, q: tuple) -> tuple:
    """``q = (Q_k[i, :4], q_k[i])`` plus one least-squares row's part, ``w M_i (M, -e)``; ``q`` itself
    when ``w M_i`` is zero (most rows have one or two nonzero entries; a zero adds nothing)."""
    wm = w * row[i]
    if wm == 0.0:
        return q
    return (q[0] + wm * row[0], q[1] + wm * row[1], q[2] + wm * row[2], q[3] + wm * row[3], q[4] - wm * e)


@njit_inline
def _fold_stage(
    k: int, work: np.ndarray, G: np.ndarray, terms: tuple, qp: tuple, n: int, z0: int, stages: np.ndarray
) -> tuple[float, int]:
    """Fold stage ``k``'s least-squares rows into its weight and add its dead-band slacks from ``z0``.

    Writes ``Q_k = sum w M'M`` into ``stages[k, :, :4]`` and ``q_k = -sum w M' e``
    (``e = M h - t``, the residual at ``u = 0``; ``h = work[:, 0]``) into ``stages[k, :, 4]``; a
    dead-band row's slack ``z`` (cost ``w (M x - t - z)^2``) gets ``H_zz = w``,
    ``H_uz = -w M G`` and ``f_z = -w e`` in ``qp = (H, f)`` (upper triangle).
    Returns the stage's constant ``sum w e^2`` and the next free slack index. The sums run in
    local values (:func:`_add_row`), written to ``stages`` once.
    """
    rows, targets, weights, deadband = terms[0], terms[1], terms[2], terms[3]
    H, f = qp
    width = 2 * (k + 1)  # x_{k+1} depends on u_0 .. u_k only
    constant = 0.0
    z = z0
    h0, h1, h2, h3 = work[0, 0], work[1, 0], work[2, 0], work[3, 0]
    q0 = q1 = q2 = q3 = (0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(rows.shape[1]):
        w = weights[k, j]
        if w == 0.0:
            continue
        row = (rows[k, j, 0], rows[k, j, 1], rows[k, j, 2], rows[k, j, 3])
        e = -targets[k, j]
        e += row[0] * h0
        e += row[1] * h1
        e += row[2] * h2
        e += row[3] * h3
        constant += w * e * e
        q0 = _add_row(w, row, 0, e, q0)
        q1 = _add_row(w, row, 1, e, q1)
        q2 = _add_row(w, row, 2, e, q2)
        q3 = _add_row(w, row, 3, e, q3)
        if deadband[k, j] > 0.0:
            for col in range(width):
                acc = 0.0
                for s in range(4):
                    acc += rows[k, j, s] * G[k, s, col]
                H[col * n + z] -= w * acc
            H[z * n + z] += w
            f[z] -= w * e
            z += 1
    for c in range(5):
        stages[k, 0, c] = q0[c]
        stages[k, 1, c] = q1[c]
        stages[k, 2, c] = q2[c]
        stages[k, 3, c] = q3[c]
    return constant, z


@njit_inline
def count_inequalities(ineq_upper: np.ndarray) -> int:
    """Present inequality rows: those with an upper bound below :data:`NO_BOUND`."""
    count = 0
    for k in range(ineq_upper.shape[0]):
        for j in range(ineq_upper.shape[1]):
            if ineq_upper[k, j] < NO_BOUND:
                count += 1
    return count


@njit_inline
def is_unicycle(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether every stage has the unicycle's sparsity, the structure :func:`_condense_unicycle` relies on.

    ``A_k`` (T, 4, 4) must be the identity but in its entries ``(0, 2), (0, 3), (1, 2), (1, 3)``
    (``d px / d(theta, v)``, ``d py / d(theta, v)``: any value), and ``B_k`` (T, 4, 2) zero but in
    ``(2, 1)`` and ``(3, 0)`` (``d theta / d omega``, ``d v / d a``: any value), exactly: what
    :func:`formation_mpc.core.model_kernels.linearize_into` and ``input_jacobian`` write.
    """
    for k in range(A.shape[0]):
        if (
            A[k, 0, 0] != 1.0 or A[k, 0, 1] != 0.0 or A[k, 1, 0] != 0.0 or A[k, 1, 1] != 1.0
            or A[k, 2, 0] != 0.0 or A[k, 2, 1] != 0.0 or A[k, 2, 2] != 1.0 or A[k, 2, 3] != 0.0
            or A[k, 3, 0] != 0.0 or A[k, 3, 1] != 0.0 or A[k, 3, 2] != 0.0 or A[k, 3, 3] != 1.0
            or B[k, 0, 0] != 0.0 or B[k, 0, 1] != 0.0 or B[k, 1, 0] != 0.0 or B[k, 1, 1] != 0.0
            or B[k, 2, 0] != 0.0 or B[k, 3, 1] != 0.0
        ):
            return False
    return True


@njit_inline
def _predict_free(k: int, A: np.ndarray, C: np.ndarray, work: np.ndarray) -> None:
    """``h <- A_k h + C_k`` (``h = work[:, 0]``, ``work[:, 1]`` scratch): the state at ``u = 0``."""
    for i in range(4):
        acc = C[k, i]
        for s in range(4):
            acc += A[k, i, s] * work[s, 0]
        work[i, 1] = acc
    for s in range(4):
        work[s, 0] = work[s, 1]


@njit_inline
def _position_rows(k: int, A: np.ndarray, B: np.ndarray, G: np.ndarray) -> None:
    """The position rows ``G[k, :2, :2k+2]`` of a unicycle (:func:`is_unicycle`), for the inequality rows.

    The heading and speed rows of ``G[k]`` are ``B``'s (``G[k, 2, 2j+1] = B[j, 2, 1]``,
    ``G[k, 3, 2j] = B[j, 3, 0]`` for ``j <= k``, zero elsewhere), so a position row adds
    ``A_k[i, 3] B[j, 3, 0]`` to its column ``2j`` and ``A_k[i, 2] B[j, 2, 1]`` to ``2j + 1``: the
    nonzero terms of ``A_k G_{k-1} + B_k``, in order. Columns from ``2k + 2`` on are not
    written (never read).
    """
    for i in range(2):
        a_theta, a_v = A[k, i, 2], A[k, i, 3]
        for j in range(k):
            G[k, i, 2 * j] = G[k - 1, i, 2 * j] + a_v * B[j, 3, 0]
            G[k, i, 2 * j + 1] = G[k - 1, i, 2 * j + 1] + a_theta * B[j, 2, 1]
        G[k, i, 2 * k] = B[k, i, 0]
        G[k, i, 2 * k + 1] = B[k, i, 1]


@njit_inline
def _constant_rows(k: int, B: np.ndarray, G: np.ndarray) -> None:
    """The heading and speed rows ``G[k, 2:, :2k+2]`` of a unicycle (``B``'s rows 2 and 3, stage by
    stage), for the dead-band rows, which read ``G`` as :func:`_fold_stage` does for any dynamics."""
    for j in range(k + 1):
        for i in range(2, 4):
            G[k, i, 2 * j] = B[j, i, 0]
            G[k, i, 2 * j + 1] = B[j, i, 1]


@njit_inline
def _unicycle_inequality_stage(
    k: int, work: np.ndarray, B: np.ndarray, G: np.ndarray, terms: tuple, qp: tuple, n: int, r0: int
) -> int:
    """Stage ``k``'s present inequality rows ``N G u - s <= g - N h`` into ``A_g`` and the bounds
    (a row with ``g >= NO_BOUND`` is absent), with ``N G[k]`` from the position rows of ``G`` and from ``B``
    (:func:`_position_rows`): the same nonzero terms in the same order. ``h = work[:, 0]``."""
    ineq_rows, ineq_upper = terms[4], terms[5]
    A_g, upper, lower = qp
    h0, h1, h2, h3 = work[0, 0], work[1, 0], work[2, 0], work[3, 0]
    r = r0
    for j in range(ineq_upper.shape[1]):
        if ineq_upper[k, j] >= NO_BOUND:
            continue
        n0, n1, n2, n3 = ineq_rows[k, j, 0], ineq_rows[k, j, 1], ineq_rows[k, j, 2], ineq_rows[k, j, 3]
        for col in range(k + 1):
            a = 2 * col
            A_g[r * n + a] = n0 * G[k, 0, a] + n1 * G[k, 1, a] + n3 * B[col, 3, 0]
            A_g[r * n + a + 1] = n0 * G[k, 0, a + 1] + n1 * G[k, 1, a + 1] + n2 * B[col, 2, 1]
        upper[n + r] = ineq_upper[k, j] - (n0 * h0 + n1 * h1 + n2 * h2 + n3 * h3)
        lower[n + r] = -NO_BOUND
        r += 1
    return r


@njit_inline
def _unicycle_recursion(i: int, A: np.ndarray, stages: np.ndarray, work: np.ndarray) -> None:
    """One backward step of the recursion for a unicycle: ``P_i = Q_i + A' P_{i+1} A``,
    ``lam_i = q_i + A' lam_{i+1}`` (``A = A_{i+1}``) with only ``A``'s nonzero entries.

    ``P`` is ``work[:, 2:6]``, ``P A`` goes to ``work[:, 6:10]``, ``lam`` is ``work[:, 10]``; each
    entry is the sum of the nonzero terms of the dense products, in their order (``A``'s ones
    multiply exactly).
    """
    p0, ap0, lam0 = 2, 6, 10
    a02, a03, a12, a13 = A[i + 1, 0, 2], A[i + 1, 0, 3], A[i + 1, 1, 2], A[i + 1, 1, 3]
    for r in range(4):
        work[r, ap0] = work[r, p0]
        work[r, ap0 + 1] = work[r, p0 + 1]
        work[r, ap0 + 2] = work[r, p0] * a02 + work[r, p0 + 1] * a12 + work[r, p0 + 2]
        work[r, ap0 + 3] = work[r, p0] * a03 + work[r, p0 + 1] * a13 + work[r, p0 + 3]
    l0, l1, l2, l3 = work[0, lam0], work[1, lam0], work[2, lam0], work[3, lam0]
    work[0, lam0] = stages[i, 0, 4] + l0
    work[1, lam0] = stages[i, 1, 4] + l1
    work[2, lam0] = stages[i, 2, 4] + (a02 * l0 + a12 * l1 + l2)
    work[3, lam0] = stages[i, 3, 4] + (a03 * l0 + a13 * l1 + l3)
    for c in range(4):
        x0, x1 = work[0, ap0 + c], work[1, ap0 + c]
        work[0, p0 + c] = stages[i, 0, c] + x0
        work[1, p0 + c] = stages[i, 1, c] + x1
        work[2, p0 + c] = stages[i, 2, c] + a02 * x0 + a12 * x1 + work[2, ap0 + c]
        work[3, p0 + c] = stages[i, 3, c] + a03 * x0 + a13 * x1 + work[3, ap0 + c]


@njit_inline
def _unicycle_backward(dyn: tuple, stages: np.ndarray, f: np.ndarray, work: np.ndarray) -> None:
    """The backward recursion for a unicycle: adds ``-B_i' lam_i`` to ``f``
    (not doubled) and leaves ``2 P_i B_i`` (4, 2) in ``stages[i, :, :2]`` (``Q_i`` is spent by then).

    ``work`` (4, 16) is scratch.
    """
    A, B = dyn[0], dyn[1]
    p0, lam0 = 2, 10
    horizon = A.shape[0]
    for i in range(horizon - 1, -1, -1):
        if i == horizon - 1:
            for r in range(4):
                work[r, lam0] = stages[i, r, 4]
                for c in range(4):
                    work[r, p0 + c] = stages[i, r, c]
        else:
            _unicycle_recursion(i, A, stages, work)
        b_v, b_w = B[i, 3, 0], B[i, 2, 1]
        f[2 * i] -= b_v * work[3, lam0]
        f[2 * i + 1] -= b_w * work[2, lam0]
        for c in range(4):  # doubled (exactly) for H = 2 (...)
            stages[i, c, 0] = 2.0 * (b_v * work[3, p0 + c])
            stages[i, c, 1] = 2.0 * (b_w * work[2, p0 + c])


@njit_inline
def _input_rows(j: int, dyn: tuple, stages: np.ndarray, H: np.ndarray, n: int) -> None:
    """Rows ``2j``, ``2j + 1`` of the input block from the diagonal on, and their mirrors:
    ``H[a, 2i + d] = 2 (B_i' P_i G_i)[d, a]``, ``i >= j``, with ``2 P_i B_i`` in ``stages[i, :, :2]``.

    Column ``a`` of ``G_i`` is ``(g_0, g_1, 0, B[j, 3, 0])`` for ``a = 2j`` and
    ``(g_0, g_1, B[j, 2, 1], 0)`` for ``a = 2j + 1``; the position entries ``g`` run down the
    stages as :func:`_position_rows` computes them (``g <- g + A_i[., 3] B[j, 3, 0]``,
    ``g <- g + A_i[., 2] B[j, 2, 1]``).
    """
    A, B = dyn[0], dyn[1]
    beta_v, beta_w = B[j, 3, 0], B[j, 2, 1]
    e0, e1, o0, o1 = B[j, 0, 0], B[j, 1, 0], B[j, 0, 1], B[j, 1, 1]  # G_j's columns 2j, 2j + 1
    v0, v1, v3 = stages[j, 0, 0], stages[j, 1, 0], stages[j, 3, 0]
    w0, w1, w2, w3 = stages[j, 0, 1], stages[j, 1, 1], stages[j, 2, 1], stages[j, 3, 1]
    diagonal = 2 * j * n + 2 * j
    H[diagonal] = v0 * e0 + v1 * e1 + v3 * beta_v
    H[diagonal + 1] = H[diagonal + n] = w0 * e0 + w1 * e1 + w3 * beta_v
    H[diagonal + n + 1] = w0 * o0 + w1 * o1 + w2 * beta_w
    for i in range(j + 1, A.shape[0]):
        e0 = e0 + A[i, 0, 3] * beta_v
        e1 = e1 + A[i, 1, 3] * beta_v
        o0 = o0 + A[i, 0, 2] * beta_w
        o1 = o1 + A[i, 1, 2] * beta_w
        v0, v1, v2, v3 = stages[i, 0, 0], stages[i, 1, 0], stages[i, 2, 0], stages[i, 3, 0]
        w0, w1, w2, w3 = stages[i, 0, 1], stages[i, 1, 1], stages[i, 2, 1], stages[i, 3, 1]
        even_v = v0 * e0 + v1 * e1 + v3 * beta_v  # H[2j, 2i]
        even_w = w0 * e0 + w1 * e1 + w3 * beta_v  # H[2j, 2i + 1]
        odd_v = v0 * o0 + v1 * o1 + v2 * beta_w  # H[2j + 1, 2i]
        odd_w = w0 * o0 + w1 * o1 + w2 * beta_w  # H[2j + 1, 2i + 1]
        row = 2 * j * n + 2 * i
        H[row] = even_v
        H[row + 1] = even_w
        H[row + n] = odd_v
        H[row + n + 1] = odd_w
        col = 2 * i * n + 2 * j
        H[col] = even_v
        H[col + 1] = odd_v
        H[col + n] = even_w
        H[col + n + 1] = odd_w


@njit_inline
def _doubled_input_costs(
    qp: tuple, params: np.ndarray, u_prev: np.ndarray, n_u: int, n: int, constant: float
) -> float:
    """The input cost ``r`` and the input-rate cost ``(D u + d)' diag(rd) (D u + d)``,
    ``d = [-u_prev, 0, ...]``, into an ``H`` already doubled and symmetric (``2 (x + y) = 2x + 2y``
    exactly):
    the diagonal and the band ``(a, a + 2)`` in both triangles; ``f`` not doubled."""
    H, f = qp
    for a in range(n_u):
        c = a % 2
        H[a * n + a] += 2.0 * (params[c] + params[2 + c])
        if a + 2 < n_u:
            H[a * n + a] += 2.0 * params[2 + c]
            H[a * n + a + 2] -= 2.0 * params[2 + c]
            H[(a + 2) * n + a] = H[a * n + a + 2]
    for c in range(2):
        f[c] -= params[2 + c] * u_prev[c]
        constant += params[2 + c] * u_prev[c] * u_prev[c]
    return constant


@njit_inline
def _doubled_slacks(qp: tuple, params: np.ndarray, sizes: tuple) -> None:
    """Double and mirror the dead-band slacks' part of ``H`` and ``f`` (DAQP's ``0.5 y'Hy``; the input block
    is doubled and mirrored already), and add the inequality slacks (``-s`` in each present row, cost
    ``rho s + mu s^2``, ``0 <= s``):
    ``f``'s first ``n_y``, the dead-band slacks' rows and columns, and the inequality slacks.

    ``qp = (H, f, A_g, upper, lower)``; ``sizes = (n, n_u, n_y, n_s, T)``.
    """
    H, f, A_g, upper, lower = qp
    n, n_u, n_y, n_s, horizon = sizes
    for a in range(n_y):
        f[a] *= 2.0
    for a in range(n_u):
        for b in range(n_u, n_y):
            H[a * n + b] *= 2.0
            H[b * n + a] = H[a * n + b]
    for a in range(n_u, n_y):  # the slacks' block is diagonal
        H[a * n + a] *= 2.0
    for r in range(n_s):
        A_g[(2 * horizon + r) * n + n_y + r] = -1.0
    for a in range(n_y, n):
        H[a * n + a] = 2.0 * params[10]
        f[a] = params[9]
        lower[a] = 0.0
        upper[a] = NO_BOUND


@njit_inline
def _unicycle_rows(qp: tuple, params: np.ndarray, B: np.ndarray, u_prev: np.ndarray, n: int) -> None:
    """The inputs' simple bounds, the speed rows ``G[k, 3]`` (read from ``B``: ``B[j, 3, 0]`` in
    columns ``2j``, ``j <= k``) and the yaw-rate change rows into ``qp = (A_g, upper, lower)``,
    ``A_g`` zero before."""
    A_g, upper, lower = qp
    horizon = B.shape[0]
    for k in range(horizon):
        upper[2 * k] = params[4]
        upper[2 * k + 1] = params[5]
        lower[2 * k] = -params[4]
        lower[2 * k + 1] = -params[5]
        for j in range(k + 1):
            A_g[k * n + 2 * j] = B[j, 3, 0]
        A_g[(horizon + k) * n + 2 * k + 1] = 1.0
        if k > 0:
            A_g[(horizon + k) * n + 2 * k - 1] = -1.0
        offset = u_prev[1] if k == 0 else 0.0
        upper[n + horizon + k] = offset + params[8]
        lower[n + horizon + k] = offset - params[8]


@njit_inline
def _condense_unicycle(dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple, sizes: tuple) -> float:
    """:func:`condense_qp` for dynamics with the unicycle's structure (:func:`is_unicycle`); the constant.

    The constant heading and speed rows of ``G`` are read from ``B``: ``G`` is built
    only for the dead-band and inequality rows, the input block of ``H`` takes the position
    rows of ``G`` as it goes (:func:`_input_rows`), row by row, each entry written once, doubled,
    into both triangles (``2 (x + y)`` is ``2x + 2y`` exactly). ``sizes = (n_z, n_s, n, m_g)``.
    """
    A, B, C, x0, u_prev = dyn
    G, H, f, A_g, upper, lower, _slack_rows, stages, work = ws
    n_z, n_s, n, n_gen = sizes
    horizon = A.shape[0]
    n_u = 2 * horizon
    if n > n_u:  # _input_rows writes every entry of H's input block
        for a in range(n_u):
            H[a * n + n_u : (a + 1) * n] = 0.0
        H[n_u * n : n * n] = 0.0
    f[:n] = 0.0
    A_g[: n_gen * n] = 0.0
    for s in range(4):
        work[s, 0] = x0[s]  # h = x_{k+1}(u = 0), from x_0
    constant = 0.0
    z = n_u
    r = 2 * horizon
    for k in range(horizon):
        _predict_free(k, A, C, work)
        if n > n_u:
            _position_rows(k, A, B, G)
        if n_z:
            _constant_rows(k, B, G)
        upper[n + k] = params[7] - work[3, 0]  # v_max - v_{k+1}(u = 0)
        lower[n + k] = params[6] - work[3, 0]  # v_min - v_{k+1}(u = 0)
        part, z = _fold_stage(k, work, G, terms, (H, f), n, z, stages)
        constant += part
        if n_s:
            r = _unicycle_inequality_stage(k, work, B, G, terms, (A_g, upper, lower), n, r)
    _unicycle_backward(dyn, stages, f, work)
    for j in range(horizon):
        _input_rows(j, dyn, stages, H, n)
    constant = _doubled_input_costs((H, f), params, u_prev, n_u, n, constant)
    _doubled_slacks((H, f, A_g, upper, lower), params, (n, n_u, n_u + n_z, n_s, horizon))
    _unicycle_rows((A_g, upper, lower), params, B, u_prev, n)
    return constant


@njit_inline
def condense_qp(dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple) -> tuple[int, int, float]:
    """Condense one MPC problem into DAQP's form, in place.

    The dynamics must have the unicycle's structure (:func:`is_unicycle`: what the
    controller's linearization writes); others are refused with ``n = -1`` and nothing
    written.

    Parameters
    ----------
    dyn : tuple
        ``(A (T, 4, 4), B (T, 4, 2), C (T, 4), x0 (4,), u_prev (2,))``.
    terms : tuple
        ``(rows (T, m, 4), targets (T, m), weights (T, m), deadband (T, m),
        ineq_rows (T, c, 4), ineq_upper (T, c))``; ``c`` may be 0.
    params : ndarray, shape (11,)
        See :data:`PARAMS`.
    ws : tuple
        ``(G (T, 4, 2T), H (>= n*n,), f (>= n,), A_g (>= m_g*n,), upper, lower (>= n + m_g,),
        slack_rows (>= T m,), stages (T, 4, 5), work (4, 16))``; the last two are scratch, and
        so is ``G`` (the unicycle's path writes only the part it reads).

    Returns
    -------
    (int, int, float)
        Variables ``n = 2T + n_z + n_s``, general rows ``m_g = 2T + n_s`` (``n_s``
        present inequality rows, those with ``g < NO_BOUND``), and
        the constant of the cost (``0.5 y'Hy + f'y + constant`` is
        :meth:`MpcProblem.cost` at the optimal slacks); ``(-1, 0, nan)`` for
        dynamics of another structure.
    """
    A, B = dyn[0], dyn[1]
    if not is_unicycle(A, B):
        return -1, 0, np.nan
    weights, deadband, ineq_upper = terms[2], terms[3], terms[5]
    upper, lower, slack_rows = ws[4], ws[5], ws[6]
    horizon = A.shape[0]
    n_u = 2 * horizon
    n_z = _count_deadband(weights, deadband, slack_rows)
    n_s = count_inequalities(ineq_upper)
    n = n_u + n_z + n_s
    n_gen = 2 * horizon + n_s
    constant = _condense_unicycle(dyn, terms, params, ws, (n_z, n_s, n, n_gen))
    m = weights.shape[1]
    for i in range(n_z):
        half = deadband[slack_rows[i] // m, slack_rows[i] % m]
        upper[n_u + i] = half
        lower[n_u + i] = -half
    return n, n_gen, constant
