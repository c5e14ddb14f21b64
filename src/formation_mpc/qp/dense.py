"""The default backend: the condensed QP solved with DAQP (dual active set).

Two paths solve the same QP. The readable one condenses with
:func:`~formation_mpc.qp.condense.condense` and calls ``daqp.solve`` afresh.
The fast one (the default when numba is installed) condenses with the compiled
:func:`~formation_mpc.qp.condense.condense_fast` into buffers it keeps, and
reuses one ``daqp.Model`` workspace per horizon, updated in place; its active
set of the previous solve is the warm start of the next.

A problem with a dead-band (:attr:`~formation_mpc.qp.problem.StateTerms.deadband`)
has slack variables after the inputs (see :mod:`formation_mpc.qp.condense`);
the compiled kernel does not build them, so the fast path hands such a problem
to the readable path (its kept DAQP workspace is left as it was). The returned
:attr:`QpSolution.u` holds the inputs alone on either path.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from formation_mpc.qp.condense import DenseWorkspace, condense
from formation_mpc.qp.problem import INPUT_SIZE, MpcProblem, QpSolution

_DAQP_STATUS = {
    1: "optimal",
    2: "optimal",  # soft-optimal: no soft constraints are used, so the same
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "initial_infeasible",
}


class DenseBackend:
    """Condense onto the inputs and solve with DAQP.

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance.
    iter_limit : int
        Largest number of active-set iterations before DAQP gives up.
    fast : bool, optional
        Use the compiled condensing and a reused DAQP workspace. Default:
        when numba is installed (see :mod:`formation_mpc.core.jit`). ``False``
        selects the readable reference path.
    warm_start : bool
        On the fast path, start DAQP from the previous solve's active set
        (default ``True``); otherwise every solve starts cold.

    Attributes
    ----------
    fast : bool
        Which path this backend takes; a :class:`~formation_mpc.control.controller.RobotController`
        follows it for its own linearization and rollouts.
    """

    name = "dense"

    def __init__(
        self,
        primal_tol: float = 1e-9,
        iter_limit: int = 1000,
        fast: bool | None = None,
        warm_start: bool = True,
    ) -> None:
        import daqp

        from formation_mpc.core.jit import jit_available

        self._daqp = daqp
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit
        self.fast = jit_available() if fast is None else bool(fast)
        self.warm_start = warm_start
        self._workspace: DenseWorkspace | None = None
        if self.fast:
            from formation_mpc.core.condense_kernels import condense_into
            from formation_mpc.core.iterate_kernels import accept_into, linearize_condense_into
            from formation_mpc.core.model_kernels import copy_checked, rollout_into

            self._condense_into = condense_into
            self._copy_checked = copy_checked
            self._rollout_into = rollout_into
            self._linearize_condense_into = linearize_condense_into
            self._accept_into = accept_into
            self._compile()
        self._model: Any = None
        self._sense: np.ndarray | None = None
        self._iterate_buffers: tuple | None = None

    def iterate(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        terms: Any,
        u_start: np.ndarray,
        dt: float,
        max_iterations: int,
        du_tolerance: float,
        weights_r_rd: np.ndarray,
        bounds: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, int, list[float], int, bool]:
        """The controller's re-linearization loop on the fast path, without per-QP objects.

        The same loop as ``RobotController.solve`` runs with :meth:`solve` (roll
        out, linearize, condense, solve, take the inputs, stop when the summed
        input change is below ``du_tolerance``), with linearizing and condensing
        in one compiled call and no :class:`MpcProblem` or :class:`QpSolution`
        built. Only for plain problems (no dead-band) on the fast path.

        Returns
        -------
        u, x_bar, iterations, qp_times_s, failures, solved
            Final inputs (T, 2) and their rollout (T + 1, 4), QPs solved, the
            time of each (condensing and DAQP, s), failed QPs, and whether any
            QP succeeded.
        """
        horizon = u_start.shape[0]
        ws = self._workspace_for(horizon)
        buffers = self._iterate_buffers
        if buffers is None or buffers[0].shape[0] != horizon or buffers[3] != dt:
            from formation_mpc.core.model_kernels import input_jacobian

            buffers = self._iterate_buffers = (
                np.empty((horizon, 4, 4)), input_jacobian(horizon, dt), np.empty((horizon, 4)), dt
            )
        A, B, C, _ = buffers
        u_bar = np.array(u_start, dtype=float)
        x_bar = np.empty((horizon + 1, 4))
        self._rollout_into(x0, u_bar, dt, x_bar)
        qp_times: list[float] = []
        failures = 0
        solved = False
        iterations = 0
        rows, targets, weights = terms.rows, terms.targets, terms.weights
        for _ in range(max_iterations):
            start = time.perf_counter()
            self._linearize_condense_into(
                x_bar, dt, A, B, C, x0, rows, targets, weights, weights_r_rd, u_prev, bounds,
                ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
            )
            try:
                u, _fval, exitflag, _info = self._daqp_solve(ws)
                ok = int(exitflag) in (1, 2)
            except Exception:  # a solver error is a failed QP, not a crash
                ok = False
            iterations += 1
            change = self._accept_into(u, u_bar, x0, dt, x_bar) if ok else -1.0
            qp_times.append(time.perf_counter() - start)
            if change < 0.0:
                self._model = None  # do not warm start from a failed solve
                failures += 1
                break
            solved = True
            if change < du_tolerance:
                break
        return u_bar, x_bar, iterations, qp_times, failures, solved

    def _workspace_for(self, horizon: int) -> DenseWorkspace:
        """The kept buffers for ``horizon``; new ones (and a new DAQP workspace) when it changed."""
        ws = self._workspace
        if ws is None or ws.horizon != horizon:
            ws = self._workspace = DenseWorkspace.for_horizon(horizon)
            self._model = None
        return ws

    def _compile(self) -> None:
        """Compile the kernels (or load them from numba's cache) now, not inside the first solve."""
        ws = DenseWorkspace.for_horizon(1)
        one = np.zeros(1)
        self._condense_into(
            np.zeros((1, 4, 4)), np.zeros((1, 4, 2)), np.zeros((1, 4)), np.zeros(4),
            np.zeros((1, 1, 4)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(2), np.zeros(2), np.zeros(2),
            1.0, 1.0, 0.0, 1.0, 1.0, ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
        )
        self._copy_checked(one, np.zeros((1, 1)))
        x = np.zeros((2, 4))
        self._rollout_into(np.zeros(4), np.zeros((1, 2)), 1.0, x)
        self._linearize_condense_into(
            x, 1.0, np.zeros((1, 4, 4)), np.zeros((1, 4, 2)), np.zeros((1, 4)), np.zeros(4),
            np.zeros((1, 1, 4)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((2, 2)), np.zeros(2),
            np.ones(5), ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
        )
        self._accept_into(np.zeros(2), np.zeros((1, 2)), np.zeros(4), 1.0, x)

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; never raises on a solver failure."""
        if self.fast:
            return self._solve_fast(problem)
        return self._solve_reference(problem)

    def _solve_reference(self, problem: MpcProblem) -> QpSolution:
        """Condense with :func:`condense` and call ``daqp.solve`` (the readable path)."""
        start = time.perf_counter()
        qp = condense(problem)
        bupper = np.ascontiguousarray(np.concatenate([qp.upper, qp.upper_g]))
        blower = np.ascontiguousarray(np.concatenate([qp.lower, qp.lower_g]))
        sense = np.zeros(bupper.size, dtype=np.int32)
        try:
            u, _fval, exitflag, info = self._daqp.solve(
                np.ascontiguousarray(qp.H),
                np.ascontiguousarray(qp.f),
                np.ascontiguousarray(qp.A_g),
                bupper,
                blower,
                sense,
                primal_tol=self.primal_tol,
                iter_limit=self.iter_limit,
            )
        except Exception as exc:  # a solver error is a result, not a crash
            return QpSolution(None, f"error: {exc}", time.perf_counter() - start)
        return _solution(u, exitflag, info, problem.horizon, time.perf_counter() - start)

    def _solve_fast(self, problem: MpcProblem) -> QpSolution:
        """Condense into the kept buffers and solve with the kept DAQP workspace.

        A problem with a dead-band goes to :meth:`_solve_reference` instead.
        """
        if problem.state_terms.has_deadband():
            return self._solve_reference(problem)
        start = time.perf_counter()
        ws = self._workspace_for(problem.horizon)
        st = problem.state_terms
        b = problem.bounds
        self._condense_into(
            problem.A, problem.B, problem.C, problem.x0, st.rows, st.targets, st.weights,
            problem.r, problem.rd, problem.u_prev,
            b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
            ws.G, ws.H, ws.f, ws.A_g, ws.upper, ws.lower,
        )
        try:
            u, _fval, exitflag, info = self._daqp_solve(ws)
        except Exception as exc:  # a solver error is a result, not a crash
            self._model = None
            return QpSolution(None, f"error: {exc}", time.perf_counter() - start)
        exitflag = int(exitflag)
        status = _DAQP_STATUS.get(exitflag, f"daqp_exitflag_{exitflag}")
        iterations = int(info["iterations"])
        if status != "optimal":
            self._model = None  # do not warm start from a failed solve
            return QpSolution(None, status, time.perf_counter() - start, iterations)
        plan = np.empty((problem.horizon, INPUT_SIZE))
        if not self._copy_checked(u, plan):
            self._model = None
            return QpSolution(None, "not_finite", time.perf_counter() - start, iterations)
        return QpSolution(plan, status, time.perf_counter() - start, iterations)

    def _daqp_solve(self, ws: DenseWorkspace) -> tuple[np.ndarray, float, int, dict]:
        """DAQP on the workspace's QP: the kept ``daqp.Model`` updated in place, set up on first use.

        Without a warm start, the constraint senses are reset to all-inactive
        at each update. A daqp older than ``daqp.Model`` solves afresh.
        """
        if not hasattr(self._daqp, "Model"):
            sense = np.zeros(ws.upper.size, dtype=np.int32)
            return self._daqp.solve(
                ws.H, ws.f, ws.A_g, ws.upper, ws.lower, sense,
                primal_tol=self.primal_tol, iter_limit=self.iter_limit,
            )
        if self._model is None:
            self._model = self._new_model(ws)
        elif self.warm_start:
            self._model.update(H=ws.H, f=ws.f, A=ws.A_g, bupper=ws.upper, blower=ws.lower)
        else:
            self._model.update(H=ws.H, f=ws.f, A=ws.A_g, bupper=ws.upper, blower=ws.lower, sense=self._sense)
        return self._model.solve()

    def _new_model(self, ws: DenseWorkspace) -> Any:
        """A DAQP workspace set up with the buffers' current QP and this backend's settings."""
        model = self._daqp.Model()
        self._sense = np.zeros(ws.upper.size, dtype=np.int32)
        settings = model.settings
        settings["primal_tol"] = self.primal_tol
        settings["iter_limit"] = self.iter_limit
        model.settings = settings
        exitflag, _setup_time = model.setup(ws.H, ws.f, ws.A_g, ws.upper, ws.lower, self._sense.copy())
        if int(exitflag) < 0:
            raise RuntimeError(f"daqp setup failed with exit flag {int(exitflag)}")
        return model


def _solution(u: np.ndarray, exitflag: int, info: Any, horizon: int, elapsed: float) -> QpSolution:
    """DAQP's output as a :class:`QpSolution` (inputs copied, slacks dropped, failures as ``u=None``)."""
    status = _DAQP_STATUS.get(int(exitflag), f"daqp_exitflag_{int(exitflag)}")
    iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
    if status != "optimal" or not np.all(np.isfinite(u)):
        return QpSolution(None, status, elapsed, iterations)
    inputs = np.asarray(u, dtype=float)[: horizon * INPUT_SIZE]
    return QpSolution(inputs.reshape(horizon, INPUT_SIZE).copy(), status, elapsed, iterations)
