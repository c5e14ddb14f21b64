"""The oracle backend: the MPC problem written literally in CVXPY.

Every piece of :class:`~formation_mpc.qp.problem.MpcProblem` appears here as
written in that module's docstring: the predicted states ``x_0 .. x_T`` are
decision variables tied to the inputs by one equality constraint per step, each
cost term is summed as stated (a dead-band row as the squared distance of its
residual to the window, in closed form, not with the slack variables the
dense backend uses), each bound is its own constraint, and each soft
inequality row is its own constraint with its own non-negative slack variable. The problem
is built afresh at every solve and handed to Clarabel at tight tolerances, so
the result agrees with an exact QP solver to about ``1e-7`` in the inputs.

Readability beats speed here: this backend is the reference the fast backends
are checked against, not the one a simulation should run with.

CVXPY is an optional dependency (the ``oracle`` extra); it is imported when a
:class:`CvxpyBackend` is constructed, so importing this module's name elsewhere
in the package costs nothing until the backend is chosen.
"""

from __future__ import annotations

import time
from types import ModuleType
from typing import Any

import numpy as np

from formation_mpc.qp.problem import INPUT_SIZE, STATE_SIZE, MpcProblem, QpSolution

_MISSING_CVXPY = 'the cvxpy backend needs cvxpy and clarabel: pip install "formation-mpc[oracle]"'


def _import_cvxpy() -> ModuleType:
    """Import CVXPY, or explain how to install it.

    Returns
    -------
    module
        The ``cvxpy`` module.

    Raises
    ------
    ImportError
        When CVXPY is not installed.
    """
    try:
        import cvxpy
    except ImportError as err:
        raise ImportError(_MISSING_CVXPY) from err
    return cvxpy


class CvxpyBackend:
    """Solve an :class:`MpcProblem` with CVXPY and Clarabel.

    Parameters
    ----------
    tol_gap_abs : float, optional
        Clarabel's absolute duality-gap tolerance (default ``1e-10``).
    tol_gap_rel : float, optional
        Clarabel's relative duality-gap tolerance (default ``1e-10``).
    tol_feas : float, optional
        Clarabel's primal and dual feasibility tolerance (default ``1e-10``).
    max_iter : int, optional
        Largest number of interior-point iterations (default ``200``).
    verbose : bool, optional
        Print the solver log (default ``False``).

    Raises
    ------
    ImportError
        When CVXPY is not installed.

    Notes
    -----
    A solve that does not end with CVXPY's status ``"optimal"`` is a failure:
    ``"optimal_inaccurate"``, the infeasible and unbounded statuses and solver
    errors all give a :class:`QpSolution` with ``u=None`` and that status as
    its word (``"solver_error"`` when the solver raised).
    """

    name = "cvxpy"

    def __init__(
        self,
        *,
        tol_gap_abs: float = 1e-10,
        tol_gap_rel: float = 1e-10,
        tol_feas: float = 1e-10,
        max_iter: int = 200,
        verbose: bool = False,
    ) -> None:
        self._cp = _import_cvxpy()
        self.solver_options: dict[str, Any] = {
            "tol_gap_abs": tol_gap_abs,
            "tol_gap_rel": tol_gap_rel,
            "tol_feas": tol_feas,
            "max_iter": max_iter,
        }
        self.verbose = verbose

    def build(self, problem: MpcProblem) -> tuple[Any, Any, Any]:
        """Write the MPC problem as a CVXPY problem.

        Parameters
        ----------
        problem : MpcProblem
            The problem to write.

        Returns
        -------
        cvx_problem : cvxpy.Problem
            The optimization problem.
        x : cvxpy.Variable, shape (T + 1, 4)
            Predicted states ``x_0 .. x_T``.
        u : cvxpy.Variable, shape (T, 2)
            Inputs ``u_0 .. u_{T-1}``.
        """
        cp = self._cp
        horizon = problem.horizon
        x = cp.Variable((horizon + 1, STATE_SIZE), name="x")
        u = cp.Variable((horizon, INPUT_SIZE), name="u")
        st = problem.state_terms
        b = problem.bounds

        constraints = [x[0] == problem.x0]
        cost_terms = []
        for k in range(horizon):
            # Dynamics x_{k+1} = A_k x_k + B_k u_k + C_k.
            constraints.append(x[k + 1] == problem.A[k] @ x[k] + problem.B[k] @ u[k] + problem.C[k])
            # State cost sum_j w[k, j] * (M[k, j] @ x_{k+1} - t[k, j])**2.
            residual = st.rows[k] @ x[k + 1] - st.targets[k]
            if st.deadband is None:
                cost_terms.append(cp.sum(cp.multiply(st.weights[k], cp.square(residual))))
            else:
                # With a dead-band of half-width b: w * dist(residual, [-b, b])**2
                # = w * max(|residual| - b, 0)**2 (b = 0: the plain square).
                beyond = cp.pos(cp.abs(residual) - st.deadband[k])
                cost_terms.append(cp.sum(cp.multiply(st.weights[k], cp.square(beyond))))
            # Input cost u_k' diag(r) u_k.
            cost_terms.append(cp.sum(cp.multiply(problem.r, cp.square(u[k]))))
            # Input-rate cost (u_k - u_{k-1})' diag(rd) (u_k - u_{k-1}), u_{-1} = u_prev.
            u_before = problem.u_prev if k == 0 else u[k - 1]
            cost_terms.append(cp.sum(cp.multiply(problem.rd, cp.square(u[k] - u_before))))

            # Bounds on the inputs, the next speed and the yaw-rate change.
            constraints += [
                cp.abs(u[k, 0]) <= b.a_max,
                cp.abs(u[k, 1]) <= b.omega_max,
                x[k + 1, 3] >= b.v_min,
                x[k + 1, 3] <= b.v_max,
                cp.abs(u[k, 1] - u_before[1]) <= b.domega_step_max,
            ]

        ineq = problem.inequalities
        if ineq is not None and ineq.count:
            # Soft rows N[k, j] @ x_{k+1} <= g[k, j] + s[k, j], s >= 0, costing rho s + mu s^2.
            slack = cp.Variable(ineq.upper.shape, nonneg=True, name="s")
            for k in range(horizon):
                for j in np.flatnonzero(ineq.upper[k] < 1e30):  # a bound of 1e30 or more: no row
                    constraints.append(ineq.rows[k, j] @ x[k + 1] <= ineq.upper[k, j] + slack[k, j])
            cost_terms.append(ineq.l1_weight * cp.sum(slack) + ineq.quadratic_weight * cp.sum_squares(slack))

        cvx_problem = cp.Problem(cp.Minimize(cp.sum(cost_terms)), constraints)
        return cvx_problem, x, u

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Build and solve the problem.

        Parameters
        ----------
        problem : MpcProblem
            The problem to solve.

        Returns
        -------
        QpSolution
            The optimal inputs (T, 2) with status ``"optimal"``, or ``u=None``
            with CVXPY's status word (or ``"solver_error"``) on failure. The
            time covers building and solving; the iterations are Clarabel's.
            Solver failures never raise.
        """
        cp = self._cp
        start = time.perf_counter()
        cvx_problem, _, u = self.build(problem)
        try:
            cvx_problem.solve(solver=cp.CLARABEL, verbose=self.verbose, **self.solver_options)
        except Exception:  # noqa: BLE001 - the oracle reports any solver failure, never raises
            return QpSolution(
                u=None,
                status="solver_error",
                solve_time_s=time.perf_counter() - start,
                iterations=_iterations(cvx_problem),
            )
        elapsed = time.perf_counter() - start

        status = str(cvx_problem.status)
        inputs = None
        if status == cp.OPTIMAL:
            if u.value is None:
                status = "no_solution"
            else:
                inputs = np.array(u.value, dtype=float).reshape(problem.horizon, INPUT_SIZE)
        return QpSolution(
            u=inputs,
            status=status,
            solve_time_s=elapsed,
            iterations=_iterations(cvx_problem),
        )


def _iterations(cvx_problem: Any) -> int:
    """Solver iterations reported by CVXPY, or 0 when it reports none."""
    stats = getattr(cvx_problem, "solver_stats", None)
    iterations = getattr(stats, "num_iters", None)
    return int(iterations) if iterations is not None else 0
