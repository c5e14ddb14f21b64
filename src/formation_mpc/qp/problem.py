"""The MPC problem of one robot as plain data.

A backend sees only this: linear time-varying dynamics, weighted least-squares
terms on the predicted states and inputs, and bounds. Every cost of the paper's
eq. 8 (path tracking, lateral error, velocity tracking, formation, input and
input-rate costs) is such a term, which keeps every backend provably solving
the same problem.

Notation (horizon ``T``, state size 4, input size 2):

* decision variables ``u_0 .. u_{T-1}`` (``u_k = [a_k, omega_k]``);
* predicted states ``x_1 .. x_T`` with ``x_{k+1} = A_k x_k + B_k u_k + C_k``
  from the measured ``x_0``;
* state cost ``sum_k sum_j w[k, j] * (M[k, j] @ x_{k+1} - t[k, j])**2``;
  a row with a dead-band half-width ``b[k, j] > 0`` costs instead
  ``w[k, j] * dist(M[k, j] @ x_{k+1} - t[k, j], [-b[k, j], b[k, j]])**2``, which
  is ``min_{|z| <= b} w * (M x - t - z)**2``: the part of the error beyond the
  window, squared (a QP with one slack variable ``z`` per such row);
* input cost ``sum_k u_k' diag(r) u_k + sum_k (u_k - u_{k-1})' diag(rd) (u_k - u_{k-1})``
  with ``u_{-1}`` the input applied last;
* bounds ``|a_k| <= a_max``, ``|omega_k| <= omega_max``,
  ``v_min <= v_{k+1} <= v_max``, ``|omega_k - omega_{k-1}| <= domega_max * dt``;
* soft linear inequality rows on the states (:class:`StateInequalities`):
  ``N[k, j] @ x_{k+1} <= g[k, j] + s[k, j]`` with a slack ``s[k, j] >= 0`` that
  costs ``rho * s + mu * s**2``. The L1 weight ``rho`` makes the penalty exact
  (a feasible constraint is met exactly once ``rho`` exceeds its multiplier),
  the slack keeps every QP feasible, and ``mu > 0`` keeps the Hessian definite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STATE_SIZE = 4
INPUT_SIZE = 2


@dataclass
class StateTerms:
    """Weighted least-squares rows on the predicted states ``x_1 .. x_T``.

    Attributes
    ----------
    rows : ndarray, shape (T, m, 4)
        Row ``rows[k, j]`` selects a linear function of state ``x_{k+1}``.
    targets : ndarray, shape (T, m)
        The value each row should take (m, rad or m/s, as the row selects).
    weights : ndarray, shape (T, m)
        Non-negative weight of each row (a zero weight switches it off).
    deadband : ndarray, shape (T, m), or None
        Half-width ``b >= 0`` of each row's allowed window, in the row's unit
        (m, rad or m/s). A row with ``b > 0`` costs ``w * dist(M x - t, [-b, b])**2``:
        nothing inside the window, the squared excess beyond it. ``b = 0``
        is an ordinary least-squares row; ``None`` (the default) means all zeros.
    """

    rows: np.ndarray
    targets: np.ndarray
    weights: np.ndarray
    deadband: np.ndarray | None = None

    def has_deadband(self) -> bool:
        """True when some row has a positive dead-band half-width."""
        return self.deadband is not None and bool(np.any(self.deadband > 0))

    @staticmethod
    def stack(parts: list[StateTerms]) -> StateTerms:
        """Concatenate several term groups along the row axis.

        The dead-bands are concatenated too, a part without one counting as
        zeros; the result has ``deadband=None`` when no part has one.
        """
        deadband = None
        if any(p.deadband is not None for p in parts):
            deadband = np.concatenate(
                [np.zeros(p.targets.shape) if p.deadband is None else p.deadband for p in parts], axis=1
            )
        return StateTerms(
            rows=np.concatenate([p.rows for p in parts], axis=1),
            targets=np.concatenate([p.targets for p in parts], axis=1),
            weights=np.concatenate([p.weights for p in parts], axis=1),
            deadband=deadband,
        )

    def excess(self, residual: np.ndarray) -> np.ndarray:
        """The part of each row's ``residual`` (T, m) outside its dead-band window.

        ``sign(r) * max(|r| - b, 0)``: the residual itself on rows without a
        dead-band, so the state cost is ``sum(weights * excess**2)``.
        """
        if self.deadband is None:
            return residual
        return np.sign(residual) * np.maximum(np.abs(residual) - self.deadband, 0.0)


@dataclass
class StateInequalities:
    """Soft linear inequality rows ``rows[k, j] @ x_{k+1} <= upper[k, j]`` on the predicted states.

    Each row has a slack ``s >= 0`` that costs ``l1_weight * s + quadratic_weight * s**2``
    (an exact penalty), so a QP with these rows is always feasible.

    Attributes
    ----------
    rows : ndarray, shape (T, c, 4)
        Row ``rows[k, j]`` is a linear function of state ``x_{k+1}``.
    upper : ndarray, shape (T, c)
        Its upper bound, in the row's unit (m for a half-plane on the position).
        A bound of ``1e30`` or more (:data:`formation_mpc.qp.condense.NO_BOUND`)
        marks the row absent, so stages may use fewer rows than ``c``.
    l1_weight : float
        Price of a unit of violation (> 0).
    quadratic_weight : float
        Price of a squared unit of violation (> 0; keeps the Hessian definite).
    """

    rows: np.ndarray
    upper: np.ndarray
    l1_weight: float
    quadratic_weight: float

    def __post_init__(self) -> None:
        if not (self.l1_weight > 0 and self.quadratic_weight > 0):
            raise ValueError(
                f"inequality penalty weights must be > 0, got l1 {self.l1_weight!r}, "
                f"quadratic {self.quadratic_weight!r}"
            )

    @property
    def count(self) -> int:
        """Rows per stage ``c``."""
        return int(self.upper.shape[1])

    def excess(self, x: np.ndarray) -> np.ndarray:
        """How far states ``x_1 .. x_T`` (T, 4) violate each row (T, c); 0 where met."""
        return np.maximum(np.einsum("kjs,ks->kj", self.rows, x) - self.upper, 0.0)

    def penalty(self, x: np.ndarray) -> float:
        """The rows' cost at states ``x_1 .. x_T`` with the slacks at their optimum."""
        s = self.excess(x)
        return float(np.sum(self.l1_weight * s + self.quadratic_weight * s**2))


@dataclass
class Bounds:
    """Bounds on inputs, speed and yaw-rate change.

    Attributes
    ----------
    a_max : float
        Largest acceleration magnitude (m/s^2).
    omega_max : float
        Largest yaw-rate magnitude (rad/s).
    v_min, v_max : float
        Speed window of the predicted states (m/s).
    domega_step_max : float
        Largest change of yaw rate between consecutive inputs (rad/s per step),
        that is ``domega_max * dt``.
    """

    a_max: float
    omega_max: float
    v_min: float
    v_max: float
    domega_step_max: float


@dataclass
class MpcProblem:
    """One robot's linearized MPC problem at one control step.

    Attributes
    ----------
    x0 : ndarray, shape (4,)
        Measured state ``[x, y, theta, v]`` (m, m, rad, m/s).
    A, B, C : ndarray, shapes (T, 4, 4), (T, 4, 2), (T, 4)
        Linearized dynamics ``x_{k+1} = A_k x_k + B_k u_k + C_k``.
    state_terms : StateTerms
        Least-squares terms on ``x_1 .. x_T``.
    r, rd : ndarray, shape (2,)
        Diagonal input and input-rate weights.
    u_prev : ndarray, shape (2,)
        Input applied at the previous control step.
    bounds : Bounds
        Constraints.
    u_guess : ndarray, shape (T, 2) or None
        A warm start (the linearization inputs); backends may ignore it.
    inequalities : StateInequalities or None
        Soft inequality rows on the states (none by default).
    """

    x0: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    state_terms: StateTerms
    r: np.ndarray
    rd: np.ndarray
    u_prev: np.ndarray
    bounds: Bounds
    u_guess: np.ndarray | None = None
    inequalities: StateInequalities | None = None

    @property
    def horizon(self) -> int:
        """Number of inputs ``T``."""
        return int(self.A.shape[0])

    def predict(self, u: np.ndarray) -> np.ndarray:
        """States ``x_0 .. x_T`` of the linear model under inputs ``u`` (T, 2)."""
        x = np.empty((self.horizon + 1, STATE_SIZE))
        x[0] = self.x0
        for k in range(self.horizon):
            x[k + 1] = self.A[k] @ x[k] + self.B[k] @ u[k] + self.C[k]
        return x

    def cost(self, u: np.ndarray) -> float:
        """Objective value of inputs ``u`` (T, 2), evaluated term by term.

        A dead-band row counts in closed form, ``w * max(|r| - b, 0)**2``,
        and an inequality row as ``rho * e + mu * e**2`` of its excess ``e``,
        that is with the slack variables at their optimum.
        """
        x = self.predict(u)[1:]
        st = self.state_terms
        residual = np.einsum("kjs,ks->kj", st.rows, x) - st.targets
        value = float(np.sum(st.weights * st.excess(residual) ** 2))
        if self.inequalities is not None:
            value += self.inequalities.penalty(x)
        value += float(np.sum(self.r * u**2))
        du = np.diff(np.vstack([self.u_prev, u]), axis=0)
        value += float(np.sum(self.rd * du**2))
        return value

    def constraint_violation(self, u: np.ndarray) -> float:
        """Largest violation of any bound by inputs ``u`` (0 when feasible)."""
        b = self.bounds
        v = self.predict(u)[1:, 3]
        domega = np.diff(np.concatenate([[self.u_prev[1]], u[:, 1]]))
        parts = [
            np.abs(u[:, 0]) - b.a_max,
            np.abs(u[:, 1]) - b.omega_max,
            b.v_min - v,
            v - b.v_max,
            np.abs(domega) - b.domega_step_max,
        ]
        return float(max(0.0, max(float(np.max(p)) for p in parts)))


@dataclass
class QpSolution:
    """What a backend returns.

    Attributes
    ----------
    u : ndarray, shape (T, 2) or None
        Optimal inputs, or None when the solve failed.
    status : str
        ``"optimal"`` or a backend-specific failure word.
    solve_time_s : float
        Time spent inside the solver call (s).
    iterations : int
        Solver iterations (active-set changes or interior-point steps).
    """

    u: np.ndarray | None
    status: str
    solve_time_s: float
    iterations: int = 0

    @property
    def ok(self) -> bool:
        """True when the backend found an optimal solution."""
        return self.u is not None and self.status == "optimal"
