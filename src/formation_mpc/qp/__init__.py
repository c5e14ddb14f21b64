"""MPC problem data and the solver backends that solve it."""

from __future__ import annotations

from typing import Protocol

from formation_mpc.qp.problem import Bounds, MpcProblem, QpSolution, StateInequalities, StateTerms

BACKEND_NAMES = ("dense", "cvxpy", "reference")


class Backend(Protocol):
    """What a solver backend provides: a name and ``solve``.

    A backend that keeps state between solves (the dense backend starts a QP from the last one's
    working set) may also provide ``start_run()``, which a planner calls before its run.
    """

    name: str

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; report failure in the solution, never raise."""
        ...


def make_backend(name: str) -> Backend:
    """A fresh backend instance by name: ``"dense"`` (the runtime), ``"cvxpy"`` or ``"reference"`` (oracles).

    Each robot gets its own instance so that a backend may keep a workspace.
    """
    if name == "dense":
        from formation_mpc.qp.dense import DenseBackend

        return DenseBackend()
    if name == "cvxpy":
        from formation_mpc.qp.cvxpy_ import CvxpyBackend

        return CvxpyBackend()
    if name == "reference":
        from formation_mpc.qp.reference import ReferenceBackend

        return ReferenceBackend()
    raise ValueError(f"unknown backend {name!r}; expected one of {', '.join(BACKEND_NAMES)}")


__all__ = [
    "BACKEND_NAMES", "Backend", "Bounds", "MpcProblem", "QpSolution", "StateInequalities", "StateTerms",
    "make_backend",
]
