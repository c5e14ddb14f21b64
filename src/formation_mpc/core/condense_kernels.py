"""Compiled condensing: :func:`formation_mpc.qp.condense.condense` written as loops into buffers.

:func:`condense_into` builds the same dense QP as the readable
:func:`~formation_mpc.qp.condense.condense` (see that module for the maths),
but exploits what the readable version leaves to numpy: the state map ``G`` is
block lower triangular (``x_{k+1}`` depends on ``u_0 .. u_k`` only), the
least-squares rows of one step fold into one 4 x 4 weight ``M' W M`` before
they meet ``G``, and the input-rate cost is banded. Everything is written into
caller-owned arrays, so a control step allocates nothing here.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit


@njit
def condense_into(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    x0: np.ndarray,
    rows: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    r: np.ndarray,
    rd: np.ndarray,
    u_prev: np.ndarray,
    a_max: float,
    omega_max: float,
    v_min: float,
    v_max: float,
    domega_step_max: float,
    G: np.ndarray,
    H: np.ndarray,
    f: np.ndarray,
    A_g: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
) -> float:
    """Condense one MPC problem into DAQP's form, in place.

    Parameters
    ----------
    A, B, C : ndarray, shapes (T, 4, 4), (T, 4, 2), (T, 4)
        Dynamics ``x_{k+1} = A_k x_k + B_k u_k + C_k``.
    x0 : ndarray, shape (4,)
        Measured state.
    rows, targets, weights : ndarray, shapes (T, m, 4), (T, m), (T, m)
        The state terms (see :class:`~formation_mpc.qp.problem.StateTerms`).
    r, rd : ndarray, shape (2,)
        Input and input-rate weights.
    u_prev : ndarray, shape (2,)
        Input applied last.
    a_max, omega_max : float
        Input bounds (m/s^2, rad/s).
    v_min, v_max : float
        Speed window (m/s).
    domega_step_max : float
        Largest yaw-rate change between inputs (rad/s per step).
    G : ndarray, shape (T, 4, 2T)
        Scratch: filled with the state map ``x_{k+1} = G[k] u + h[k]``.
    H : ndarray, shape (2T, 2T)
        Filled with the Hessian ``2 (L' W L + R + D' Rd D)``.
    f : ndarray, shape (2T,)
        Filled with the linear term.
    A_g : ndarray, shape (2T, 2T)
        Filled with the speed rows ``G[k, 3]`` then the yaw-rate change rows.
    upper, lower : ndarray, shape (4T,)
        Filled with the input bounds then the bounds of the ``A_g`` rows.

    Returns
    -------
    float
        The constant of the cost, so that ``0.5 u'Hu + f'u + constant`` is
        :meth:`MpcProblem.cost`.
    """
    horizon = A.shape[0]
    n_u = 2 * horizon
    n_rows = rows.shape[1]
    h = np.empty(4)
    h_next = np.empty(4)
    Q = np.empty((4, 4))
    q = np.empty(4)
    QG = np.empty((4, n_u))
    for i in range(n_u):
        f[i] = 0.0
        for j in range(n_u):
            H[i, j] = 0.0
    constant = 0.0
    for s in range(4):
        h[s] = x0[s]
    for k in range(horizon):
        width = 2 * (k + 1)  # x_{k+1} depends on u_0 .. u_k only
        # G[k] = A_k G[k-1] + [0 .. B_k .. 0], h_k = A_k h_{k-1} + C_k
        for i in range(4):
            acc = C[k, i]
            for s in range(4):
                acc += A[k, i, s] * h[s]
            h_next[i] = acc
            for n in range(2 * k):
                acc = 0.0
                for s in range(4):
                    acc += A[k, i, s] * G[k - 1, s, n]
                G[k, i, n] = acc
            G[k, i, 2 * k] = B[k, i, 0]
            G[k, i, 2 * k + 1] = B[k, i, 1]
            for n in range(width, n_u):
                G[k, i, n] = 0.0
        for s in range(4):
            h[s] = h_next[s]
        upper[n_u + k] = v_max - h[3]  # v_max - v_{k+1}(u = 0)
        lower[n_u + k] = v_min - h[3]  # v_min - v_{k+1}(u = 0)
        # fold the rows of this step: Q = M' W M, q = M' W (t - M h), constant += sum w (M h - t)^2
        for i in range(4):
            q[i] = 0.0
            for j in range(4):
                Q[i, j] = 0.0
        for j in range(n_rows):
            w = weights[k, j]
            if w == 0.0:
                continue
            e = -targets[k, j]
            for s in range(4):
                e += rows[k, j, s] * h[s]
            constant += w * e * e
            for i in range(4):
                wm = w * rows[k, j, i]
                q[i] -= wm * e
                for s in range(4):
                    Q[i, s] += wm * rows[k, j, s]
        # H += G' Q G, f -= G' q over the nonzero columns
        for i in range(4):
            for n in range(width):
                acc = 0.0
                for s in range(4):
                    acc += Q[i, s] * G[k, s, n]
                QG[i, n] = acc
        for n in range(width):
            acc_f = 0.0
            for i in range(4):
                acc_f += G[k, i, n] * q[i]
            f[n] -= acc_f
            for m in range(n, width):
                acc = 0.0
                for i in range(4):
                    acc += G[k, i, n] * QG[i, m]
                H[n, m] += acc
    # input cost r and input-rate cost (D u + d)' diag(rd) (D u + d), d = [-u_prev, 0, ...]
    for n in range(n_u):
        c = n % 2
        H[n, n] += r[c] + rd[c]
        if n + 2 < n_u:
            H[n, n] += rd[c]
            H[n, n + 2] -= rd[c]
    for c in range(2):
        f[c] -= rd[c] * u_prev[c]
        constant += rd[c] * u_prev[c] * u_prev[c]
    for n in range(n_u):
        f[n] *= 2.0
        H[n, n] *= 2.0
        for m in range(n + 1, n_u):
            H[n, m] *= 2.0
            H[m, n] = H[n, m]
    # bounds: inputs, speed rows G[k, 3] (offsets set above), yaw-rate change rows
    for k in range(horizon):
        upper[2 * k] = a_max
        upper[2 * k + 1] = omega_max
        lower[2 * k] = -a_max
        lower[2 * k + 1] = -omega_max
        for n in range(n_u):
            A_g[k, n] = G[k, 3, n]
            A_g[horizon + k, n] = 0.0
        A_g[horizon + k, 2 * k + 1] = 1.0
        if k > 0:
            A_g[horizon + k, 2 * k - 1] = -1.0
        offset = u_prev[1] if k == 0 else 0.0
        upper[n_u + horizon + k] = offset + domega_step_max
        lower[n_u + horizon + k] = offset - domega_step_max
    return constant
