"""The readable dense backend: :func:`~formation_mpc.qp.condense.condense` and ``daqp.solve``.

The same QP as :class:`~formation_mpc.qp.dense.DenseBackend`, built by the
readable numpy condensing and solved through DAQP's Python interface. It is a
test oracle (the compiled core must agree with it to rounding), not a runtime path.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from formation_mpc.qp.condense import DenseQp, condense
from formation_mpc.qp.dense import DAQP_STATUS
from formation_mpc.qp.problem import INPUT_SIZE, MpcProblem, QpSolution


class ReferenceBackend:
    """Condense with :func:`condense` and solve with ``daqp.solve``, afresh at each call.

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance.
    iter_limit : int
        Largest number of active-set iterations before DAQP gives up.
    """

    name = "reference"
    compiled = False

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        import daqp

        self._daqp = daqp
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; never raises on a solver failure."""
        start = time.perf_counter()
        return solve_condensed(
            self._daqp, condense(problem), problem.horizon, start,
            primal_tol=self.primal_tol, iter_limit=self.iter_limit,
        )


def solve_condensed(daqp: Any, qp: DenseQp, horizon: int, start: float, **options: Any) -> QpSolution:
    """Solve a condensed QP with ``daqp.solve``; never raises on a solver failure.

    Parameters
    ----------
    daqp : module
        The ``daqp`` Python interface.
    qp : DenseQp
        The condensed problem (inputs first, then any slack variables).
    horizon : int
        Number of inputs ``T``; the first ``2 T`` variables are the plan.
    start : float
        ``time.perf_counter()`` when the solve began, so condensing counts in its time (s).
    **options
        Passed to ``daqp.solve`` (``primal_tol``, ``iter_limit``).
    """
    bupper = np.ascontiguousarray(np.concatenate([qp.upper, qp.upper_g]))
    blower = np.ascontiguousarray(np.concatenate([qp.lower, qp.lower_g]))
    sense = np.zeros(bupper.size, dtype=np.int32)
    try:
        u, _fval, exitflag, info = daqp.solve(
            np.ascontiguousarray(qp.H), np.ascontiguousarray(qp.f), np.ascontiguousarray(qp.A_g),
            bupper, blower, sense, **options,
        )
    except Exception as exc:  # a solver error is a result, not a crash
        return QpSolution(None, f"error: {exc}", time.perf_counter() - start)
    elapsed = time.perf_counter() - start
    status = DAQP_STATUS.get(int(exitflag), f"daqp_exitflag_{int(exitflag)}")
    iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
    if status != "optimal" or not np.all(np.isfinite(u)):
        return QpSolution(None, "not_finite" if status == "optimal" else status, elapsed, iterations)
    inputs = np.asarray(u, dtype=float)[: horizon * INPUT_SIZE]
    return QpSolution(inputs.reshape(horizon, INPUT_SIZE).copy(), status, elapsed, iterations)
