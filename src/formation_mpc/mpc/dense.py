"""The default backend: the condensed QP solved with DAQP (dual active set)."""

from __future__ import annotations

import time

import numpy as np

from formation_mpc.mpc.condense import condense
from formation_mpc.mpc.problem import INPUT_SIZE, MpcProblem, QpSolution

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
    """

    name = "dense"

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; never raises on a solver failure."""
        start = time.perf_counter()
        qp = condense(problem)
        n_u = qp.f.size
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
        elapsed = time.perf_counter() - start
        status = _DAQP_STATUS.get(int(exitflag), f"daqp_exitflag_{int(exitflag)}")
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if status != "optimal" or not np.all(np.isfinite(u)):
            return QpSolution(None, status, elapsed, iterations)
        return QpSolution(
            np.asarray(u, dtype=float).reshape(n_u // INPUT_SIZE, INPUT_SIZE).copy(),
            status,
            elapsed,
            iterations,
        )
