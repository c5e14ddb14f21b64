"""The default backend: the condensed QP solved by DAQP's C code, in one compiled call.

:meth:`DenseBackend.solve` condenses an :class:`~formation_mpc.qp.problem.MpcProblem`
with the compiled kernel of :mod:`formation_mpc.core.condense_kernels` into
buffers it keeps (inputs, dead-band slacks and inequality slacks; see
:mod:`formation_mpc.qp.condense`) and solves it with ``daqp_quadprog`` called
from compiled code (:mod:`formation_mpc.core.daqp_c`), cold-started. A backend
condenses and solves, nothing more: linearization and the re-linearization
loop belong to the controller. The readable twin, condensed by
:func:`~formation_mpc.qp.condense.condense` and solved by ``daqp.solve``, is
:class:`formation_mpc.qp.reference.ReferenceBackend`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms
from formation_mpc.qp.problem import INPUT_SIZE, MpcProblem, QpSolution

DAQP_STATUS = {
    1: "optimal",
    2: "optimal",  # soft-optimal: DAQP's own soft constraints are not used, so the same
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "initial_infeasible",
    -100: "not_finite",
    -101: "unsupported_dynamics",  # core.qp_kernel.UNSUPPORTED_DYNAMICS: not the unicycle's structure
}


@dataclass
class DaqpBuffers:
    """DAQP's working arrays for QPs of up to ``size`` variables and ``rows`` constraints.

    Attributes
    ----------
    sense : ndarray of int32, shape (rows,)
        Constraint states (reset before each cold solve).
    x : ndarray, shape (size,)
        The solution.
    lam : ndarray, shape (rows,)
        The multipliers.
    problem, result : ndarray of int64
        The C structs (:mod:`formation_mpc.core.daqp_c`).
    settings : ndarray of uint8
        DAQP's settings struct.
    work : ndarray of int64
        A DAQP workspace set up once for QPs of this size
        (:func:`formation_mpc.core.daqp_c.workspace_buffer`), its memory freed
        with the array.
    least_distance : tuple
        ``(R (n^2,), M (m * n,), d_upper, d_lower (m,), v, x_unc, scratch, z (n,), work, (primal_tol,
        least_distance_from), warm (int64, (2,)))`` for QPs of up to ``n`` variables and ``m``
        constraints (:meth:`for_workspace`): the QP's least-distance
        form as :func:`formation_mpc.core.ldp_kernel.least_distance_form` builds it, and a DAQP
        workspace set up for that form
        (:func:`formation_mpc.core.daqp_c.solve_least_distance`); ``warm`` holds the variables and
        rows of the QP whose multipliers ``lam`` holds, from which the next solve starts.
    """

    sense: np.ndarray
    x: np.ndarray
    lam: np.ndarray
    problem: np.ndarray
    result: np.ndarray
    settings: np.ndarray
    work: np.ndarray
    least_distance: tuple

    @classmethod
    def for_workspace(
        cls, ws: DenseWorkspace, primal_tol: float, iter_limit: int, least_distance_from: int | None = None
    ) -> DaqpBuffers:
        """Buffers matching the sizes of ``ws``.

        ``least_distance_from``: the fewest variables of a QP whose least-distance form is built in
        compiled code (:func:`formation_mpc.core.qp_kernel.solve_condensed`); default
        :data:`formation_mpc.core.ldp_kernel.MIN_VARIABLES`. Benchmarks set it to time either way.

        The form's buffers hold QPs of up to ``4T`` variables (the ``2T`` inputs and as many slacks)
        and ``8T`` constraints when ``ws`` has a horizon ``T`` (larger QPs go to DAQP's own setup), not
        every slack ``ws`` has room for (500 variables and 700 constraints at ``T = 20``, three per
        stage and term row): setting up DAQP's workspace for those and touching its memory took
        1.5 ms a run there, and 0.13 ms at ``T = 5``, a few percent of a run.
        """
        from formation_mpc.core.daqp_c import settings_buffer, struct_buffers, workspace_buffer
        from formation_mpc.core.ldp_kernel import MIN_VARIABLES

        if least_distance_from is None:
            least_distance_from = MIN_VARIABLES
        problem, result = struct_buffers()
        rows, size = ws.upper.size, ws.f.size
        settings = settings_buffer(primal_tol, iter_limit)
        horizon = getattr(ws, "horizon", None)
        n, m = (size, rows) if horizon is None else (min(size, 4 * horizon), min(rows, 8 * horizon))
        vectors = tuple(np.zeros(n) for _ in range(4))  # v, x_unc, scratch, z
        least_distance = (
            np.zeros(n * n), np.zeros(m * n), np.zeros(m), np.zeros(m), *vectors,
            workspace_buffer(n, m, settings, least_distance=True),
            np.array([primal_tol, float(least_distance_from)]),
            np.zeros(2, dtype=np.int64),
        )
        return cls(
            sense=np.zeros(rows, dtype=np.int32), x=np.zeros(size), lam=np.zeros(rows),
            problem=problem, result=result, settings=settings,
            work=workspace_buffer(size, rows, settings), least_distance=least_distance,
        )

    def start_cold(self) -> None:
        """Forget the working set of the last QP solved in these buffers: the next solve starts cold."""
        self.least_distance[10][:] = 0

    def as_tuple(self) -> tuple:
        """``(sense, x, lam, problem, result, settings, work, least_distance)``, the kernel's ``solver``
        argument."""
        return (
            self.sense, self.x, self.lam, self.problem, self.result, self.settings, self.work,
            self.least_distance,
        )


class DenseBackend:
    """Condense onto the inputs (and slacks) and solve with DAQP's C routine.

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance.
    iter_limit : int
        Largest number of active-set iterations before DAQP gives up.

    Attributes
    ----------
    compiled : bool
        True: a controller may run its compiled loop with this backend's
        buffers (:meth:`buffers_for`), which condenses and solves exactly as
        :meth:`solve` does.
    """

    name = "dense"
    compiled = True

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000) -> None:
        from formation_mpc.core.qp_kernel import solve_qp

        self._solve_qp = solve_qp
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit
        self._workspace: DenseWorkspace | None = None
        self._daqp: DaqpBuffers | None = None

    def buffers_for(
        self, horizon: int, n_terms: int, n_inequalities: int
    ) -> tuple[DenseWorkspace, DaqpBuffers]:
        """The kept buffers, grown when a QP of these sizes does not fit."""
        ws = self._workspace
        if ws is None or not ws.fits(horizon, n_terms, n_inequalities):
            ws = self._workspace = DenseWorkspace.for_sizes(horizon, n_terms, n_inequalities)
            self._daqp = DaqpBuffers.for_workspace(ws, self.primal_tol, self.iter_limit)
        assert self._daqp is not None
        return ws, self._daqp

    def start_run(self) -> None:
        """Start the next QP cold, not from the last one's working set: a run's results then do not depend
        on what this backend solved before it (a planner calls this for each of its backends)."""
        if self._daqp is not None:
            self._daqp.start_cold()

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; never raises on a solver failure."""
        start = time.perf_counter()
        terms = kernel_terms(problem)
        ws, daqp = self.buffers_for(problem.horizon, terms[1].shape[1], terms[5].shape[1])
        try:
            flag, _n, iterations = self._solve_qp(
                kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers(), daqp.as_tuple()
            )
        except Exception as exc:  # a solver error is a result, not a crash
            return QpSolution(None, f"error: {exc}", time.perf_counter() - start)
        status = DAQP_STATUS.get(int(flag), f"daqp_exitflag_{int(flag)}")
        if status != "optimal":
            return QpSolution(None, status, time.perf_counter() - start, int(iterations))
        u = daqp.x[: problem.horizon * INPUT_SIZE].reshape(problem.horizon, INPUT_SIZE).copy()
        return QpSolution(u, status, time.perf_counter() - start, int(iterations))
