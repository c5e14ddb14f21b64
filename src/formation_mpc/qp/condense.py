"""Condensing: the MPC problem as a dense QP over the inputs alone.

Eliminating the states with ``x = G u + h`` turns :class:`MpcProblem` into

    minimize    0.5 u' H u + f' u
    subject to  lower <= u <= upper            (input bounds)
                lower_g <= A_g u <= upper_g    (speed and yaw-rate-change rows)

with ``u = [a_0, omega_0, a_1, omega_1, ...]``. The constant part of the cost
is kept as ``constant`` so that ``0.5 u'Hu + f'u + constant`` equals
:meth:`MpcProblem.cost` exactly.

Dead-band rows (:attr:`StateTerms.deadband`) add one slack variable each, so
the decision vector becomes ``y = [u, z]``. With the residuals ``L u + e`` of
all least-squares rows (weights ``W``), ``S`` the selection of the dead-band
rows and ``R`` the input and input-rate terms,

    cost = (L u + e - S z)' W (L u + e - S z) + (input terms)

    H = 2 [[L'WL + R,  -L'WS],      f = 2 [L'We + (rate offset),
           [-S'WL,      S'WS]]             -S'We]

with the simple bounds ``-b <= z <= b`` after the input bounds and the
general rows padded with zeros in the ``z`` columns. Minimizing over ``z``
gives back :meth:`MpcProblem.cost`: the optimal slack is ``clip(L u + e, -b, b)``
row by row. A slack is made only for a row with ``b > 0`` and ``w > 0`` (a
zero-weight row costs nothing, and its slack would leave ``H`` singular), so
``H`` stays positive definite whenever the input weights ``r`` are positive.

:func:`condense` is the readable reference. :func:`condense_fast` builds the
same QP with the compiled kernel of :mod:`formation_mpc.core.condense_kernels`
into the reusable buffers of a :class:`DenseWorkspace`; the two agree to
rounding (``tests/test_fast_path.py``). The kernel knows no dead-bands:
:func:`condense_fast` hands a problem with one to :func:`condense`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation_mpc.qp.problem import INPUT_SIZE, STATE_SIZE, MpcProblem


@dataclass
class DenseQp:
    """A condensed QP (see the module docstring).

    Attributes
    ----------
    H, f : ndarray, shapes (n, n), (n,)
        Hessian and linear term over ``y = [u, z]``, ``n = 2T + n_z``.
    constant : float
        Constant part of the cost.
    lower, upper : ndarray, shape (n,)
        Simple bounds: the input bounds, then ``-b``, ``b`` of the slacks.
    A_g, lower_g, upper_g : ndarray, shapes (2T, n), (2T,), (2T,)
        Speed rows, then yaw-rate change rows, and their bounds.
    slack_rows : ndarray of int, shape (n_z,)
        Row of each slack in the flattened ``(T, m)`` state terms
        (``k * m + j``); empty without dead-band.
    """

    H: np.ndarray
    f: np.ndarray
    constant: float
    lower: np.ndarray
    upper: np.ndarray
    A_g: np.ndarray
    lower_g: np.ndarray
    upper_g: np.ndarray
    slack_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))

    @property
    def n_slack(self) -> int:
        """Number of slack variables ``n_z`` after the inputs."""
        return int(self.slack_rows.size)


def state_map(problem: MpcProblem) -> tuple[np.ndarray, np.ndarray]:
    """Affine map from inputs to predicted states.

    Returns
    -------
    G : ndarray, shape (T, 4, 2T)
    h : ndarray, shape (T, 4)
        ``x_{k+1} = G[k] @ u + h[k]`` with ``u`` the flattened inputs.
    """
    horizon = problem.horizon
    n_u = INPUT_SIZE * horizon
    G = np.zeros((horizon, STATE_SIZE, n_u))
    h = np.empty((horizon, STATE_SIZE))
    g_prev = np.zeros((STATE_SIZE, n_u))
    h_prev = problem.x0
    for k in range(horizon):
        G[k] = problem.A[k] @ g_prev
        G[k][:, INPUT_SIZE * k : INPUT_SIZE * (k + 1)] += problem.B[k]
        h[k] = problem.A[k] @ h_prev + problem.C[k]
        g_prev, h_prev = G[k], h[k]
    return G, h


def condense(problem: MpcProblem) -> DenseQp:
    """Condense ``problem`` into a :class:`DenseQp`."""
    horizon = problem.horizon
    n_u = INPUT_SIZE * horizon
    G, h = state_map(problem)
    st = problem.state_terms
    # residual = L u + e, one entry per least-squares row
    L = np.einsum("kjs,ksn->kjn", st.rows, G).reshape(-1, n_u)
    e = (np.einsum("kjs,ks->kj", st.rows, h) - st.targets).ravel()
    w = st.weights.ravel()
    Lw = L * w[:, None]
    H = L.T @ Lw
    f = Lw.T @ e
    constant = float(e @ (w * e))

    # input cost and input-rate cost: (D u + d)' diag(rd) (D u + d)
    r = np.tile(problem.r, horizon)
    rd = np.tile(problem.rd, horizon)
    D = np.eye(n_u) - np.eye(n_u, k=-INPUT_SIZE)
    d = np.zeros(n_u)
    d[:INPUT_SIZE] = -problem.u_prev
    H += np.diag(r) + D.T @ (D * rd[:, None])
    f += D.T @ (rd * d)
    constant += float(d @ (rd * d))

    b = problem.bounds
    upper = np.tile([b.a_max, b.omega_max], horizon).astype(float)
    lower = -upper
    # speed rows: v_{k+1} = G[k, 3] u + h[k, 3]
    A_v = G[:, 3, :]
    # yaw-rate change rows: omega_k - omega_{k-1}, k = 1..T-1; k = 0 against u_prev
    A_w = np.zeros((horizon, n_u))
    for k in range(horizon):
        A_w[k, INPUT_SIZE * k + 1] = 1.0
        if k > 0:
            A_w[k, INPUT_SIZE * (k - 1) + 1] = -1.0
    w_offset = np.zeros(horizon)
    w_offset[0] = problem.u_prev[1]
    A_g = np.vstack([A_v, A_w])
    lower_g = np.concatenate([b.v_min - h[:, 3], w_offset - b.domega_step_max])
    upper_g = np.concatenate([b.v_max - h[:, 3], w_offset + b.domega_step_max])

    slack_rows = np.zeros(0, dtype=np.intp)
    if st.deadband is not None:
        half_width = np.asarray(st.deadband, dtype=float).ravel()
        slack_rows = np.flatnonzero((half_width > 0) & (w > 0))
    if slack_rows.size:
        # residual L u + e - S z: S picks the slack rows, so L'WS = (W L)[slack]' and S'WS = diag(w[slack])
        cross = -Lw[slack_rows].T
        H = np.block([[H, cross], [cross.T, np.diag(w[slack_rows])]])
        f = np.concatenate([f, -w[slack_rows] * e[slack_rows]])
        lower = np.concatenate([lower, -half_width[slack_rows]])
        upper = np.concatenate([upper, half_width[slack_rows]])
        A_g = np.hstack([A_g, np.zeros((A_g.shape[0], slack_rows.size))])
    return DenseQp(
        H=2.0 * H,
        f=2.0 * f,
        constant=constant,
        lower=lower,
        upper=upper,
        A_g=A_g,
        lower_g=lower_g,
        upper_g=upper_g,
        slack_rows=slack_rows,
    )


@dataclass
class DenseWorkspace:
    """Buffers of one horizon's condensed QP, filled in place by :func:`condense_fast`.

    Attributes
    ----------
    G : ndarray, shape (T, 4, 2T)
        The state map (scratch).
    H : ndarray, shape (2T, 2T)
        Hessian.
    f : ndarray, shape (2T,)
        Linear term.
    A_g : ndarray, shape (2T, 2T)
        Speed rows, then yaw-rate change rows.
    upper, lower : ndarray, shape (4T,)
        Input bounds followed by the bounds of the ``A_g`` rows, the layout
        DAQP takes (simple bounds first).
    """

    G: np.ndarray
    H: np.ndarray
    f: np.ndarray
    A_g: np.ndarray
    upper: np.ndarray
    lower: np.ndarray

    @classmethod
    def for_horizon(cls, horizon: int) -> DenseWorkspace:
        """Zeroed buffers for horizon ``T``."""
        n_u = INPUT_SIZE * horizon
        return cls(
            G=np.zeros((horizon, STATE_SIZE, n_u)),
            H=np.zeros((n_u, n_u)),
            f=np.zeros(n_u),
            A_g=np.zeros((2 * horizon, n_u)),
            upper=np.zeros(n_u + 2 * horizon),
            lower=np.zeros(n_u + 2 * horizon),
        )

    @property
    def horizon(self) -> int:
        """Number of inputs ``T`` the buffers hold."""
        return int(self.G.shape[0])


def condense_fast(problem: MpcProblem, workspace: DenseWorkspace | None = None) -> DenseQp:
    """Condense ``problem`` with the compiled kernel; same QP as :func:`condense`.

    Parameters
    ----------
    problem : MpcProblem
        The problem to condense.
    workspace : DenseWorkspace, optional
        Buffers to fill (a fresh one when omitted or of another horizon).

    Returns
    -------
    DenseQp
        Views into the workspace buffers: valid until the workspace is filled again.
        A problem with a dead-band (slack variables, which the kernel does not
        build) is condensed by :func:`condense` instead, into fresh arrays.
    """
    from formation_mpc.core.condense_kernels import condense_into

    if problem.state_terms.has_deadband():
        return condense(problem)
    if workspace is None or workspace.horizon != problem.horizon:
        workspace = DenseWorkspace.for_horizon(problem.horizon)
    ws = workspace
    st = problem.state_terms
    b = problem.bounds
    constant = condense_into(
        problem.A, problem.B, problem.C, problem.x0, st.rows, st.targets, st.weights,
        problem.r, problem.rd, problem.u_prev,
        b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
        ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
    )
    n_u = ws.f.size
    return DenseQp(
        H=ws.H,
        f=ws.f,
        constant=float(constant),
        lower=ws.lower[:n_u],
        upper=ws.upper[:n_u],
        A_g=ws.A_g,
        lower_g=ws.lower[n_u:],
        upper_g=ws.upper[n_u:],
    )
