"""The authors' scripts' input costs, as a change to the condensed QP (readable, numpy).

Two things the scripts do with the inputs that eq. 8 and eqs. 12-13 do not:

* a jerk penalty ``w sum_t (a_{t+2} - 2 a_{t+1} + a_t)^2`` over ``t = 0 .. T-3``
  (``weights.jerk``; Single-Leader.py ``cost += 500.0 * cvxpy.square(jerk)``,
  Dual-Leader.py 100);
* the input-rate cost ``Rd`` and the yaw-rate-change bound only between
  inputs of the horizon (``if t < (T - 1): ... u[:, t + 1] - u[:, t]``), not
  between the input applied last and ``u_0`` (``weights.rate_from_applied =
  false``).

:func:`adjust_condensed` applies both to the QP that
:func:`formation_mpc.qp.condense.condense` builds, and :class:`InputCostBackend`
solves it with DAQP. The default QP is untouched: the controller uses this
backend only when one of the two settings differs from its default
(:func:`uses_input_costs`).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from formation_mpc.qp.condense import DenseQp, condense
from formation_mpc.qp.problem import INPUT_SIZE, MpcProblem, QpSolution
from formation_mpc.qp.reference import solve_condensed
from formation_mpc.settings.schema import Settings

_FREE = 1e9  # a bound DAQP never reaches: the row is free


def uses_input_costs(settings: Settings) -> bool:
    """True when ``weights.jerk > 0`` or ``weights.rate_from_applied`` is off."""
    return settings.weights.jerk > 0 or not settings.weights.rate_from_applied


def jerk_matrix(horizon: int) -> np.ndarray:
    """Second differences of the accelerations: (max(T - 2, 0), 2T) on the flattened inputs."""
    rows = max(horizon - 2, 0)
    J = np.zeros((rows, INPUT_SIZE * horizon))
    for t in range(rows):
        J[t, INPUT_SIZE * t] = 1.0
        J[t, INPUT_SIZE * (t + 1)] = -2.0
        J[t, INPUT_SIZE * (t + 2)] = 1.0
    return J


def adjust_condensed(qp: DenseQp, problem: MpcProblem, jerk: float, rate_from_applied: bool) -> DenseQp:
    """``qp`` (the condensed ``problem``) with the jerk penalty and without the applied-input rate terms.

    The condensed objective is ``0.5 u' H u + f' u + constant``. The jerk
    penalty adds ``jerk ||J u||^2``; dropping the rate cost between the
    applied input ``u_prev`` and ``u_0`` removes ``(u_0 - u_prev)' diag(rd)
    (u_0 - u_prev)`` and frees the first yaw-rate-change row.
    """
    H = qp.H.copy()
    f = qp.f.copy()
    constant = qp.constant
    lower_g, upper_g = qp.lower_g.copy(), qp.upper_g.copy()
    if jerk > 0:
        J = jerk_matrix(problem.horizon)
        H[: J.shape[1], : J.shape[1]] += 2.0 * jerk * (J.T @ J)
    if not rate_from_applied:
        rd = np.asarray(problem.rd, dtype=float)
        u_prev = np.asarray(problem.u_prev, dtype=float)
        first = np.arange(INPUT_SIZE)
        H[first, first] -= 2.0 * rd
        f[first] += 2.0 * rd * u_prev
        constant -= float(u_prev @ (rd * u_prev))
        omega_row = problem.horizon  # after the T speed rows: omega_0 - omega_prev
        lower_g[omega_row], upper_g[omega_row] = -_FREE, _FREE
    return replace(qp, H=H, f=f, constant=constant, lower_g=lower_g, upper_g=upper_g)


def adjusted_cost(problem: MpcProblem, u: np.ndarray, jerk: float, rate_from_applied: bool) -> float:
    """The objective of :func:`adjust_condensed`, term by term (its readable definition)."""
    value = problem.cost(u)
    if jerk > 0 and u.shape[0] >= 3:
        a = u[:, 0]
        value += jerk * float(np.sum((a[2:] - 2.0 * a[1:-1] + a[:-2]) ** 2))
    if not rate_from_applied:
        du = u[0] - problem.u_prev
        value -= float(np.sum(problem.rd * du**2))
    return value


class InputCostBackend:
    """DAQP on the condensed QP with :func:`adjust_condensed` applied (readable path).

    Parameters
    ----------
    jerk : float
        Jerk penalty weight (s^6/m^2... per (m/s^2)^2 of second difference).
    rate_from_applied : bool
        Keep the rate cost and bound between the applied input and ``u_0``.
    """

    name = "dense"
    fast = False

    def __init__(self, jerk: float, rate_from_applied: bool) -> None:
        import daqp

        self._daqp = daqp
        self.jerk = float(jerk)
        self.rate_from_applied = bool(rate_from_applied)

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem`` with the scripts' input costs; never raises on a solver failure."""
        start = time.perf_counter()
        qp = adjust_condensed(condense(problem), problem, self.jerk, self.rate_from_applied)
        return solve_condensed(self._daqp, qp, problem.horizon, start)
