"""One robot's iteratively linearized MPC with warm starts (section IV-C).

The controller owns the model and the loop: it linearizes the unicycle around
the rollout of its current inputs, hands the linear problem to its backend
(which condenses and solves), and repeats. With a backend that declares
``compiled = True`` (the dense DAQP backend) the same loop runs as one compiled
call (:func:`formation_mpc.core.robot_step.iterate`); with any other backend,
or with ``keep_problems``, it runs as written below, one
:class:`~formation_mpc.qp.problem.MpcProblem` per QP: that readable loop is the
definition the compiled one is tested against.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from formation_mpc.control.input_costs import InputCostBackend, uses_input_costs
from formation_mpc.qp import Backend, Bounds, MpcProblem, StateInequalities, StateTerms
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


def uses_scripts_loop(settings: Settings) -> bool:
    """True when a scripts' mechanism changes the loop (linearization, prediction, input costs)."""
    mpc = settings.mpc
    return mpc.linearization != "trajectory" or mpc.prediction != "rollout" or uses_input_costs(settings)


class RobotController:
    """Iterative linear MPC of one robot.

    Parameters
    ----------
    settings : Settings
        Horizon, step, iterations, weights and limits.
    backend : Backend
        The QP solver (one instance per robot, so it may keep a workspace).
    keep_problems : bool
        Run the readable loop and keep every :class:`MpcProblem` solved in
        :attr:`problems` (for re-solving them with another backend, e.g. in
        ``formation-mpc bench``).

    Attributes
    ----------
    plan : ndarray, shape (T, 2) or None
        The last plan, the warm start of the next step.
    problems : list of MpcProblem
        The problems solved so far when ``keep_problems`` is on.
    compiled : bool
        True when the loop runs compiled (the backend declares ``compiled``).
    """

    def __init__(self, settings: Settings, backend: Backend, *, keep_problems: bool = False) -> None:
        self.settings = settings
        self.backend = backend
        self.keep_problems = keep_problems
        self.problems: list[MpcProblem] = []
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
        # the scripts' mechanisms run the readable loop only (the compiled one is the equations')
        self.compiled = bool(getattr(backend, "compiled", False)) and not uses_scripts_loop(settings)
        if uses_input_costs(settings):  # the scripts' jerk and rate terms
            self.backend = InputCostBackend(settings.weights.jerk, settings.weights.rate_from_applied)
        self._loop: CompiledLoop | None = None  # built at the first solve (a team on the core never needs it)
        self.plan: np.ndarray | None = None
        self.consecutive_fallbacks = 0

    @property
    def _core(self) -> CompiledLoop | None:
        """The compiled loop of this controller (built when first asked for), None unless :attr:`compiled`."""
        if self._loop is None and self.compiled:
            self._loop = CompiledLoop(self)
        return self._loop

    def warm_start(self) -> np.ndarray:
        """The previous plan shifted by one step (last input repeated), or zeros."""
        horizon = self.settings.mpc.horizon
        if self.plan is None:
            return np.zeros((horizon, 2))
        return np.concatenate((self.plan[1:], self.plan[-1:]))

    def solve(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        terms: StateTerms,
        inequalities: StateInequalities | None = None,
    ) -> ControlResult:
        """Plan inputs from state ``x0`` for the cost ``terms`` and the soft ``inequalities``.

        Re-linearizes around the rollout of the current inputs until the summed
        absolute input change is below ``du_tolerance`` or ``max_iterations``
        QPs were solved. A failed QP keeps the last good iterate; when none
        succeeded, the shifted previous plan is used, or a braking plan when
        there is none or the plan has been shifted ``T - 1`` times in a row.
        """
        start = time.perf_counter()
        u_bar = self.warm_start()
        if self._core is not None and not self.keep_problems:
            core = self._core
            u_bar, x_bar, iterations, failures, solved = core.iterate(x0, u_prev, terms, inequalities, u_bar)
            elapsed = time.perf_counter() - start
            qp_times = [elapsed / iterations] * iterations  # the compiled loop times the step, not each QP
        else:
            u_bar, x_bar, iterations, qp_times, failures, solved = self._iterate_problems(
                x0, u_prev, terms, inequalities, u_bar
            )
        return self._finish(x0, u_prev, u_bar, x_bar, iterations, qp_times, failures, solved, start)

    def _iterate_problems(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        terms: StateTerms,
        inequalities: StateInequalities | None,
        u_bar: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, int, list[float], int, bool]:
        """The re-linearization loop, one :class:`MpcProblem` per QP through ``backend.solve``."""
        mpc = self.settings.mpc
        dt = mpc.dt
        x_bar = rollout(x0, u_bar, dt)
        linearize_ = scripts_linearize if mpc.linearization == "scripts" else linearize
        qp_times: list[float] = []
        failures = 0
        solved = False
        iterations = 0
        for _ in range(mpc.max_iterations):
            A, B, C = linearize_(x_bar[:-1], u_bar, dt)
            problem = MpcProblem(
                x0=x0, A=A, B=B, C=C, state_terms=terms, r=self.r, rd=self.rd,
                u_prev=u_prev, bounds=self.bounds, u_guess=u_bar, inequalities=inequalities,
            )
            if self.keep_problems:
                self.problems.append(problem)
            solution = self.backend.solve(problem)
            iterations += 1
            qp_times.append(solution.solve_time_s)
            if not solution.ok:
                failures += 1
                break
            du = float(np.sum(np.abs(solution.u - u_bar)))
            u_bar = solution.u
            x_bar = rollout(x0, u_bar, dt)
            solved = True
            if du < mpc.du_tolerance:
                break
        if mpc.prediction == "linear" and solved:  # the scripts share the last QP's own prediction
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
            x_bar = rollout(x0, u_bar, dt)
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


class CompiledLoop:
    """A controller's static data packed once; its loop run by :func:`~formation_mpc.core.robot_step.iterate`.

    Parameters
    ----------
    controller : RobotController
        Whose settings, weights and bounds are packed; its backend provides
        the condensing and DAQP buffers (``buffers_for``).
    """

    def __init__(self, controller: RobotController) -> None:
        from formation_mpc.core.model_kernels import input_jacobian
        from formation_mpc.core.robot_step import iterate

        s = controller.settings
        b = controller.bounds
        horizon = s.mpc.horizon
        self._iterate = iterate
        self._backend = controller.backend
        self.params = np.array([
            *controller.r, *controller.rd, b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
            0.0, 0.0,
        ], dtype=float)
        self.model = (np.empty((horizon, 4, 4)), input_jacobian(horizon, s.mpc.dt), np.empty((horizon, 4)))
        self.loop = (float(s.mpc.dt), int(s.mpc.max_iterations), float(s.mpc.du_tolerance))
        self._no_rows = (np.zeros((horizon, 0, 4)), np.zeros((horizon, 0)))
        self._zero_deadband: np.ndarray = np.zeros((horizon, 0))

    def terms(self, terms: StateTerms, inequalities: StateInequalities | None) -> tuple:
        """The kernel's ``terms`` tuple (contiguous arrays; zeros for a missing dead-band)."""
        deadband = terms.deadband
        if deadband is None:
            if self._zero_deadband.shape != terms.targets.shape:
                self._zero_deadband = np.zeros(terms.targets.shape)
            deadband = self._zero_deadband
        if inequalities is None:
            rows, upper = self._no_rows
        else:
            rows, upper = inequalities.rows, inequalities.upper
            self.params[9] = inequalities.l1_weight
            self.params[10] = inequalities.quadratic_weight
        return tuple(
            a if a.flags.c_contiguous and a.dtype == np.float64 else np.ascontiguousarray(a, dtype=float)
            for a in (terms.rows, terms.targets, terms.weights, deadband, rows, upper)
        )

    def iterate(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        terms: StateTerms,
        inequalities: StateInequalities | None,
        u_start: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, int, int, bool]:
        """The loop from ``u_start`` (T, 2): final inputs, their rollout, QPs, failures, success."""
        packed = self.terms(terms, inequalities)
        horizon = u_start.shape[0]
        ws, daqp = self._backend.buffers_for(horizon, packed[1].shape[1], packed[5].shape[1])
        u_bar = np.array(u_start, dtype=float)
        x_bar = np.empty((horizon + 1, 4))
        state = (np.ascontiguousarray(x0, dtype=float), np.ascontiguousarray(u_prev, dtype=float))
        iterations, failures, solved = self._iterate(
            state, packed, (u_bar, x_bar), self.model, (self.params, ws.buffers(), daqp.as_tuple()), self.loop
        )
        return u_bar, x_bar, int(iterations), int(failures), bool(solved)
