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

Soft inequality rows (:class:`StateInequalities`, ``c`` per stage) add one
slack ``s >= 0`` each, after the dead-band slacks: ``y = [u, z, s]``. A row
whose bound is :data:`NO_BOUND` or more is absent (no row, no slack), so a
stage may use fewer rows than ``c``. Row
``(k, j)`` becomes the general row ``N G[k] u - s_kj <= g - N h[k]`` (no lower
bound), and the slacks cost ``rho * s + mu * s**2``: ``H_ss = 2 mu I``,
``f_s = rho``, bounds ``0 <= s`` (upper :data:`NO_BOUND`). These rows come
after the speed and yaw-rate change rows.

:func:`condense` is the readable reference. :func:`condense_fast` builds the
same QP with the compiled kernel of :mod:`formation_mpc.core.condense_kernels`
into the reusable buffers of a :class:`DenseWorkspace`; the two agree to
rounding (``tests/test_fast_path.py``). The kernel takes the unicycle's
linearized dynamics (its structure is checked at every call); :func:`condense`
takes any.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation_mpc.qp.problem import INPUT_SIZE, STATE_SIZE, MpcProblem

NO_BOUND = 1e30
"""A bound this large is no bound (DAQP's ``DAQP_INF``)."""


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
    A_g, lower_g, upper_g : ndarray, shapes (2T + n_s, n), (2T + n_s,), (2T + n_s,)
        Speed rows, then yaw-rate change rows, then the inequality rows, and their bounds.
    slack_rows : ndarray of int, shape (n_z,)
        Row of each slack in the flattened ``(T, m)`` state terms
        (``k * m + j``); empty without dead-band.
    n_inequality : int
        Number of inequality slacks ``n_s`` (last in ``y``): the present rows.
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
    n_inequality: int = 0

    @property
    def n_slack(self) -> int:
        """Number of dead-band slack variables ``n_z`` after the inputs."""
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
    H, f = 2.0 * H, 2.0 * f
    n_s = 0
    if problem.inequalities is not None and problem.inequalities.count:
        H, f, lower, upper, A_g, lower_g, upper_g = _with_inequalities(
            problem, G, h, (H, f, lower, upper, A_g, lower_g, upper_g)
        )
        n_s = int(np.count_nonzero(problem.inequalities.upper < NO_BOUND))
    return DenseQp(
        H=H,
        f=f,
        constant=constant,
        lower=lower,
        upper=upper,
        A_g=A_g,
        lower_g=lower_g,
        upper_g=upper_g,
        slack_rows=slack_rows,
        n_inequality=n_s,
    )


def _with_inequalities(problem: MpcProblem, G: np.ndarray, h: np.ndarray, qp: tuple) -> tuple:
    """The QP ``(H, f, lower, upper, A_g, lower_g, upper_g)`` with the inequality slacks appended."""
    H, f, lower, upper, A_g, lower_g, upper_g = qp
    ineq = problem.inequalities
    present = ineq.upper.ravel() < NO_BOUND  # a row bounded by NO_BOUND is absent
    n_s = int(np.count_nonzero(present))
    n_y = H.shape[0]
    N = np.einsum("kjs,ksn->kjn", ineq.rows, G).reshape(ineq.upper.size, -1)[present]  # on the inputs
    rows = np.zeros((n_s, n_y + n_s))
    rows[:, : N.shape[1]] = N
    rows[:, n_y:] = -np.eye(n_s)
    bound = (ineq.upper - np.einsum("kjs,ks->kj", ineq.rows, h)).ravel()[present]
    H_s = 2.0 * ineq.quadratic_weight * np.eye(n_s)
    H = np.block([[H, np.zeros((n_y, n_s))], [np.zeros((n_s, n_y)), H_s]])
    return (
        H,
        np.concatenate([f, np.full(n_s, float(ineq.l1_weight))]),
        np.concatenate([lower, np.zeros(n_s)]),
        np.concatenate([upper, np.full(n_s, NO_BOUND)]),
        np.vstack([np.hstack([A_g, np.zeros((A_g.shape[0], n_s))]), rows]),
        np.concatenate([lower_g, np.full(n_s, -NO_BOUND)]),
        np.concatenate([upper_g, bound]),
    )


@dataclass
class DenseWorkspace:
    """Buffers of condensed QPs up to a size, filled in place by the compiled kernel.

    Sized for horizon ``T``, up to ``m`` least-squares rows and ``c`` inequality
    rows per stage: up to ``n = 2T + T m + T c`` variables (inputs, dead-band
    slacks, inequality slacks) and ``m_g = 2T + T c`` general rows. ``H`` and
    ``A_g`` are flat, row-major with the row length of the QP last condensed
    (DAQP's layout); :meth:`qp` gives them their shapes.

    Attributes
    ----------
    G : ndarray, shape (T, 4, 2T)
        The state map (scratch).
    H, f : ndarray, shapes (n * n,), (n,)
        Hessian and linear term.
    A_g : ndarray, shape (m_g * n,)
        Speed rows, yaw-rate change rows, inequality rows.
    upper, lower : ndarray, shape (n + m_g,)
        Simple bounds of every variable, then the bounds of the ``A_g`` rows.
    slack_rows : ndarray of int, shape (T m,)
        Flat term row of each dead-band slack.
    stages : ndarray, shape (T, 4, 5)
        Each stage's folded state weight and linear term (scratch).
    work : ndarray, shape (4, 16)
        Small scratch of the backward recursion.
    """

    G: np.ndarray
    H: np.ndarray
    f: np.ndarray
    A_g: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    slack_rows: np.ndarray
    stages: np.ndarray
    work: np.ndarray

    @classmethod
    def for_sizes(cls, horizon: int, n_terms: int, n_inequalities: int = 0) -> DenseWorkspace:
        """Zeroed buffers for horizon ``T``, ``m`` term rows and ``c`` inequality rows per stage."""
        n_u = INPUT_SIZE * horizon
        n = n_u + horizon * (n_terms + n_inequalities)
        m_g = 2 * horizon + horizon * n_inequalities
        return cls(
            G=np.zeros((horizon, STATE_SIZE, n_u)),
            H=np.zeros(n * n),
            f=np.zeros(n),
            A_g=np.zeros(m_g * n),
            upper=np.zeros(n + m_g),
            lower=np.zeros(n + m_g),
            slack_rows=np.zeros(max(horizon * n_terms, 1), dtype=np.int64),
            stages=np.zeros((horizon, STATE_SIZE, STATE_SIZE + 1)),
            work=np.zeros((STATE_SIZE, 16)),
        )

    @property
    def horizon(self) -> int:
        """Number of inputs ``T`` the buffers hold."""
        return int(self.G.shape[0])

    def fits(self, horizon: int, n_terms: int, n_inequalities: int) -> bool:
        """True when a QP of these sizes fits in the buffers."""
        n = INPUT_SIZE * horizon + horizon * (n_terms + n_inequalities)
        m_g = 2 * horizon + horizon * n_inequalities
        return horizon == self.horizon and self.f.size >= n and self.A_g.size >= m_g * n

    def buffers(self) -> tuple:
        """``(G, H, f, A_g, upper, lower, slack_rows, stages, work)``, the kernel's ``ws`` argument."""
        return (self.G, self.H, self.f, self.A_g, self.upper, self.lower, self.slack_rows, self.stages,
                self.work)

    def qp(self, n: int, m_g: int, constant: float, n_z: int) -> DenseQp:
        """The last condensed QP (``n`` variables, ``m_g`` general rows) as a :class:`DenseQp` of views."""
        n_u = INPUT_SIZE * self.horizon
        return DenseQp(
            H=self.H[: n * n].reshape(n, n),
            f=self.f[:n],
            constant=float(constant),
            lower=self.lower[:n],
            upper=self.upper[:n],
            A_g=self.A_g[: m_g * n].reshape(m_g, n),
            lower_g=self.lower[n : n + m_g],
            upper_g=self.upper[n : n + m_g],
            slack_rows=self.slack_rows[:n_z].astype(np.intp),
            n_inequality=n - n_u - n_z,
        )


def kernel_params(problem: MpcProblem) -> np.ndarray:
    """The weights and bounds of ``problem`` packed as the kernel's ``params`` (see ``PARAMS``)."""
    b = problem.bounds
    ineq = problem.inequalities
    return np.array([
        problem.r[0], problem.r[1], problem.rd[0], problem.rd[1],
        b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
        ineq.l1_weight if ineq is not None else 0.0, ineq.quadratic_weight if ineq is not None else 0.0,
    ], dtype=float)


def kernel_terms(problem: MpcProblem) -> tuple:
    """The state terms and inequality rows of ``problem`` as the kernel's ``terms`` tuple."""
    st = problem.state_terms
    horizon = problem.horizon
    deadband = st.deadband if st.deadband is not None else np.zeros(st.targets.shape)
    ineq = problem.inequalities
    rows = ineq.rows if ineq is not None else np.zeros((horizon, 0, STATE_SIZE))
    upper = ineq.upper if ineq is not None else np.zeros((horizon, 0))
    return tuple(
        np.ascontiguousarray(a, dtype=float) for a in (st.rows, st.targets, st.weights, deadband, rows, upper)
    )


def kernel_dynamics(problem: MpcProblem) -> tuple:
    """``(A, B, C, x0, u_prev)`` of ``problem``, contiguous, the kernel's ``dyn`` tuple."""
    return tuple(
        np.ascontiguousarray(a, dtype=float)
        for a in (problem.A, problem.B, problem.C, problem.x0, problem.u_prev)
    )


def condense_fast(problem: MpcProblem, workspace: DenseWorkspace | None = None) -> DenseQp:
    """Condense ``problem`` with the compiled kernel; the same QP as :func:`condense`.

    Parameters
    ----------
    problem : MpcProblem
        The problem to condense.
    workspace : DenseWorkspace, optional
        Buffers to fill (fresh ones when omitted or too small).

    Returns
    -------
    DenseQp
        Views into the workspace buffers: valid until the workspace is filled again.
    """
    from formation_mpc.core.condense_kernels import condense_qp

    terms = kernel_terms(problem)
    m, c = terms[1].shape[1], terms[5].shape[1]
    if workspace is None or not workspace.fits(problem.horizon, m, c):
        workspace = DenseWorkspace.for_sizes(problem.horizon, m, c)
    dyn, params = kernel_dynamics(problem), kernel_params(problem)
    n, m_g, constant = condense_qp(dyn, terms, params, workspace.buffers())
    if n < 0:
        raise ValueError("condense_fast takes the unicycle's linearized dynamics only "
                         "(formation_mpc.core.model_kernels); condense() takes any")
    n_z = n - m_g  # n = 2T + n_z + n_s and m_g = 2T + n_s
    return workspace.qp(n, m_g, constant, n_z)
