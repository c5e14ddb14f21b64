"""MPC problem data and the solver backends that solve it."""

from __future__ import annotations

from typing import Protocol

from formation_mpc.qp.problem import Bounds, MpcProblem, QpSolution, StateTerms

BACKEND_NAMES = ("dense", "cvxpy")


class Backend(Protocol):
    """What a solver backend provides: a name and ``solve``."""

    name: str

    def solve(self, problem: MpcProblem) -> QpSolution:
        """Solve ``problem``; report failure in the solution, never raise."""
        ...


def make_backend(name: str) -> Backend:
    """A fresh backend instance by name (``"dense"`` or ``"cvxpy"``).

    Each robot gets its own instance so that a backend may keep a workspace.
    """
    if name == "dense":
        from formation_mpc.qp.dense import DenseBackend

        return DenseBackend()
    if name == "cvxpy":
        from formation_mpc.qp.cvxpy_ import CvxpyBackend

        return CvxpyBackend()
    raise ValueError(f"unknown backend {name!r}; expected one of {', '.join(BACKEND_NAMES)}")


__all__ = ["BACKEND_NAMES", "Backend", "Bounds", "MpcProblem", "QpSolution", "StateTerms", "make_backend"]
