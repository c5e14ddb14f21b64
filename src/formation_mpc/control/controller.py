"""One robot's iteratively linearized MPC with warm starts (section IV-C)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from formation_mpc.control.input_costs import InputCostBackend, uses_input_costs
from formation_mpc.qp import Backend, Bounds, MpcProblem, StateTerms
from formation_mpc.settings.schema import Settings
from formation_mpc.world.model import linearize, rollout


@dataclass
class ControlResult:
    """What one control step of one robot produced.

    Attributes
    ----------
    u : ndarray, shape (T, 2)
        Planned inputs; ``u[0]`` is applied.
    prediction : ndarray, shape (T + 1, 4)
        Nonlinear rollout of ``u`` from the measured state.
    iterations : int
        QP solves made.
    qp_failures : int
        QP solves that failed.
    fallback : str or None
        ``None`` when an optimal plan was found, else ``"shifted"`` (the
        previous plan moved by one step) or ``"brake"``.
    qp_times_s : list of float
        Time of each QP solve (s).
    step_time_s : float
        Wall time of the whole control step (s).
    """

    u: np.ndarray
    prediction: np.ndarray
    iterations: int
    qp_failures: int
    fallback: str | None
    qp_times_s: list[float]
    step_time_s: float


class ReferenceNumerics:
    """The readable model functions a control step calls: :func:`rollout`, :func:`linearize`."""

    def rollout(self, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """States ``x_0 .. x_T`` (T + 1, 4) under inputs ``u`` (T, 2); see :func:`rollout`."""
        return rollout(x0, u, dt)

    def linearize(
        self, x_bar: np.ndarray, u_bar: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A, B, C`` around ``(x_bar, u_bar)``; see :func:`linearize`."""
        return linearize(x_bar, u_bar, dt)

    def change(self, u_new: np.ndarray, u_old: np.ndarray) -> float:
        """Summed absolute input change between two plans (T, 2)."""
        return float(np.sum(np.abs(u_new - u_old)))


class CompiledNumerics:
    """The same functions through the compiled kernels of :mod:`formation_mpc.core.model_kernels`.

    ``B`` does not depend on the linearization point, so one read-only array
    per horizon and step is shared by every problem.
    """

    def __init__(self) -> None:
        from formation_mpc.core import model_kernels as kernels

        self._kernels = kernels
        self._B: np.ndarray | None = None
        self._B_dt = 0.0
        self.rollout(np.zeros(4), np.zeros((1, 2)), 1.0)  # compile or load now, not in the first step
        self.linearize(np.zeros((1, 4)), np.zeros((1, 2)), 1.0)
        self.change(np.zeros((1, 2)), np.zeros((1, 2)))

    def rollout(self, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Same as :meth:`ReferenceNumerics.rollout`."""
        out = np.empty((u.shape[0] + 1, 4))
        self._kernels.rollout_into(x0, u, dt, out)
        return out

    def linearize(
        self, x_bar: np.ndarray, u_bar: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Same as :meth:`ReferenceNumerics.linearize`."""
        horizon = u_bar.shape[0]
        A = np.empty((horizon, 4, 4))
        C = np.empty((horizon, 4))
        self._kernels.linearize_into(x_bar, dt, A, C)
        B = self._B
        if B is None or B.shape[0] != horizon or self._B_dt != dt:
            B = self._B = self._kernels.input_jacobian(horizon, dt)
            self._B_dt = dt
        return A, B, C

    def change(self, u_new: np.ndarray, u_old: np.ndarray) -> float:
        """Same as :meth:`ReferenceNumerics.change`."""
        return self._kernels.input_change(u_new, u_old)


def scripts_linearize(
    x_bar: np.ndarray, u_bar: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The authors' scripts' linearization (``mpc.linearization = "scripts"``).

    ``predict_motion`` copies the measured state into ``xbar[:, 0]`` and
    fills only x, y and yaw of the later steps, so the speed of the
    linearization point is 0 after the first step; ``get_linear_model_matrix``
    returns ``C = np.zeros(NX)``. ``A`` and ``B`` are eq. 14 at that point.
    """
    point = np.array(x_bar, dtype=float, copy=True)
    point[1:, 3] = 0.0
    A, B, _ = linearize(point, u_bar, dt)
    return A, B, np.zeros((point.shape[0], 4))


class ScriptsLinearization:
    """``numerics`` with :func:`scripts_linearize` in place of its ``linearize``."""

    def __init__(self, numerics: ReferenceNumerics | CompiledNumerics) -> None:
        self._numerics = numerics

    def rollout(self, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """The wrapped numerics' rollout."""
        return self._numerics.rollout(x0, u, dt)

    def linearize(
        self, x_bar: np.ndarray, u_bar: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`scripts_linearize`."""
        return scripts_linearize(x_bar, u_bar, dt)

    def change(self, u_new: np.ndarray, u_old: np.ndarray) -> float:
        """The wrapped numerics' input change."""
        return self._numerics.change(u_new, u_old)


def _contiguous(terms: StateTerms) -> StateTerms:
    """``terms`` with C-contiguous float arrays (itself when they already are)."""
    arrays = (terms.rows, terms.targets, terms.weights)
    if all(a.flags.c_contiguous and a.dtype == np.float64 for a in arrays):
        return terms
    rows, targets, weights = (np.ascontiguousarray(a, dtype=float) for a in arrays)
    return replace(terms, rows=rows, targets=targets, weights=weights)


def braking_plan(
    x0: np.ndarray, u_prev: np.ndarray, bounds: Bounds, horizon: int, dt: float
) -> np.ndarray:
    """Inputs that brake as hard as allowed and bring the yaw rate to zero within its rate bound."""
    u = np.zeros((horizon, 2))
    v = float(x0[3])
    omega = float(u_prev[1])
    for k in range(horizon):
        a = float(np.clip(-v / dt, -bounds.a_max, bounds.a_max))
        omega = float(np.clip(0.0, omega - bounds.domega_step_max, omega + bounds.domega_step_max))
        u[k] = (a, omega)
        v += a * dt
    return u


class RobotController:
    """Iterative linear MPC of one robot.

    Parameters
    ----------
    settings : Settings
        Horizon, step, iterations, weights and limits.
    backend : Backend
        The QP solver (one instance per robot, so it may keep a workspace).
    fast : bool, optional
        Linearize and roll out with :class:`CompiledNumerics` instead of
        :class:`ReferenceNumerics`. Default: whatever ``backend.fast`` says (``False``
        for a backend without that attribute), so ``DenseBackend(fast=False)``
        runs the readable reference path end to end.
    keep_problems : bool
        Keep every :class:`MpcProblem` solved in :attr:`problems` (for
        re-solving them with another backend, e.g. in ``formation-mpc bench``).

    Attributes
    ----------
    plan : ndarray, shape (T, 2) or None
        The last plan, the warm start of the next step.
    problems : list of MpcProblem
        The problems solved so far when ``keep_problems`` is on.
    """

    def __init__(
        self,
        settings: Settings,
        backend: Backend,
        *,
        fast: bool | None = None,
        keep_problems: bool = False,
    ) -> None:
        self.settings = settings
        self.backend = backend
        self.fast = bool(getattr(backend, "fast", False)) if fast is None else bool(fast)
        self.keep_problems = keep_problems
        self.problems: list[MpcProblem] = []
        self.numerics: ReferenceNumerics | CompiledNumerics | ScriptsLinearization = (
            CompiledNumerics() if self.fast else ReferenceNumerics()
        )
        if settings.mpc.linearization == "scripts":
            self.numerics = ScriptsLinearization(self.numerics)
        lim = settings.limits
        self.bounds = Bounds(
            a_max=lim.a_max,
            omega_max=lim.omega_max,
            v_min=lim.v_min,
            v_max=lim.v_max,
            domega_step_max=lim.domega_max * settings.mpc.dt,
        )
        self.r = np.asarray(settings.weights.r, dtype=float)
        self.rd = np.asarray(settings.weights.rd, dtype=float)
        self._weights_r_rd = np.vstack([self.r, self.rd])
        self._bounds_array = np.array([
            lim.a_max, lim.omega_max, lim.v_min, lim.v_max, lim.domega_max * settings.mpc.dt,
        ])
        # the backend's own iteration loop (fast path only; the loop below is its definition)
        self._iterate = getattr(backend, "iterate", None) if self.fast else None
        if settings.mpc.linearization != "trajectory" or settings.mpc.prediction != "rollout":
            self._iterate = None  # the compiled loop linearizes on the trajectory and shares the rollout
        if uses_input_costs(settings):  # the scripts' jerk and rate terms: readable QP only
            self.backend = InputCostBackend(settings.weights.jerk, settings.weights.rate_from_applied)
            self._iterate = None
        self.plan: np.ndarray | None = None
        self.consecutive_fallbacks = 0

    def warm_start(self) -> np.ndarray:
        """The previous plan shifted by one step (last input repeated), or zeros."""
        horizon = self.settings.mpc.horizon
        if self.plan is None:
            return np.zeros((horizon, 2))
        return np.concatenate((self.plan[1:], self.plan[-1:]))

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, terms: StateTerms) -> ControlResult:
        """Plan inputs from state ``x0`` for the cost ``terms``.

        Re-linearizes around the rollout of the current inputs until the summed
        absolute input change is below ``du_tolerance`` or ``max_iterations``
        QPs were solved. A failed QP keeps the last good iterate; when none
        succeeded, the shifted previous plan is used, or a braking plan when
        there is none or the plan has been shifted ``T - 1`` times in a row.
        """
        start = time.perf_counter()
        mpc = self.settings.mpc
        dt = mpc.dt
        if self.fast:
            x0 = np.ascontiguousarray(x0, dtype=float)
            u_prev = np.ascontiguousarray(u_prev, dtype=float)
            terms = _contiguous(terms)
        u_bar = self.warm_start()
        if self._iterate is not None and not self.keep_problems and terms.deadband is None:
            u_bar, x_bar, iterations, qp_times, failures, solved = self._iterate(
                x0, u_prev, terms, u_bar, dt, mpc.max_iterations, mpc.du_tolerance,
                self._weights_r_rd, self._bounds_array,
            )
        else:
            u_bar, x_bar, iterations, qp_times, failures, solved = self._iterate_problems(
                x0, u_prev, terms, u_bar
            )
        return self._finish(x0, u_prev, u_bar, x_bar, iterations, qp_times, failures, solved, start)

    def _iterate_problems(
        self, x0: np.ndarray, u_prev: np.ndarray, terms: StateTerms, u_bar: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int, list[float], int, bool]:
        """The re-linearization loop, one :class:`MpcProblem` per QP through ``backend.solve``."""
        mpc = self.settings.mpc
        dt = mpc.dt
        numerics = self.numerics
        x_bar = numerics.rollout(x0, u_bar, dt)
        linear = self.settings.mpc.prediction == "linear"
        qp_times: list[float] = []
        failures = 0
        solved = False
        iterations = 0
        for _ in range(mpc.max_iterations):
            A, B, C = numerics.linearize(x_bar[:-1], u_bar, dt)
            problem = MpcProblem(
                x0=x0, A=A, B=B, C=C, state_terms=terms, r=self.r, rd=self.rd,
                u_prev=u_prev, bounds=self.bounds, u_guess=u_bar,
            )
            if self.keep_problems:
                self.problems.append(problem)
            solution = self.backend.solve(problem)
            iterations += 1
            qp_times.append(solution.solve_time_s)
            if not solution.ok:
                failures += 1
                break
            du = numerics.change(solution.u, u_bar)
            u_bar = solution.u
            x_bar = numerics.rollout(x0, u_bar, dt)
            solved = True
            if du < mpc.du_tolerance:
                break
        if linear and solved:  # the scripts share the last QP's own prediction (x.value)
            x_bar = problem.predict(u_bar)
        return u_bar, x_bar, iterations, qp_times, failures, solved

    def _finish(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        u_bar: np.ndarray,
        x_bar: np.ndarray,
        iterations: int,
        qp_times: list[float],
        failures: int,
        solved: bool,
        start: float,
    ) -> ControlResult:
        """Fall back when no QP succeeded, keep the plan, and report the step."""
        mpc = self.settings.mpc
        dt = mpc.dt
        numerics = self.numerics
        fallback = None
        if solved:
            self.consecutive_fallbacks = 0
        else:
            self.consecutive_fallbacks += 1
            if self.plan is not None and self.consecutive_fallbacks < mpc.horizon:
                fallback = "shifted"
                u_bar = self._clip(self.warm_start(), u_prev)
            else:
                fallback = "brake"
                u_bar = braking_plan(x0, u_prev, self.bounds, mpc.horizon, dt)
            x_bar = numerics.rollout(x0, u_bar, dt)
        self.plan = u_bar
        return ControlResult(
            u=u_bar,
            prediction=x_bar,
            iterations=iterations,
            qp_failures=failures,
            fallback=fallback,
            qp_times_s=qp_times,
            step_time_s=time.perf_counter() - start,
        )

    def _clip(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Inputs held inside the input bounds and the yaw-rate change bound."""
        b = self.bounds
        out = u.copy()
        out[:, 0] = np.clip(out[:, 0], -b.a_max, b.a_max)
        omega = float(u_prev[1])
        for k in range(out.shape[0]):
            omega = float(np.clip(out[k, 1], omega - b.domega_step_max, omega + b.domega_step_max))
            omega = float(np.clip(omega, -b.omega_max, b.omega_max))
            out[k, 1] = omega
        return out
