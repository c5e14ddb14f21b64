"""The plant: the robots' true states, what the controllers measure, and what actually moves them.

Everything random in a run is drawn here, from the one generator of the run,
in a fixed order (initial placement; then per step the measurement noise and
the actuation noise), so a run is reproducible from its seed and a noise-free
run draws no random numbers at all.

Between the controllers and the plant sits an optional *input filter*: a
callable ``input_filter(t, measured, inputs) -> inputs`` with ``t`` the time
(s), ``measured`` the measured states (n, 4) and ``inputs`` the commanded
``[a, omega]`` (n, 2); it returns the inputs (n, 2) the actuators receive. It
is applied to every step's inputs, braking included, after the control delay
and before actuation noise and faults. A safety filter goes there.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from formation_mpc.core.sim_kernels import (
    braking_inputs,
    delay_inputs,
    team_step_states,
)
from formation_mpc.errors import InputError
from formation_mpc.settings.schema import Settings

InputFilter = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


class Plant:
    """True states of a team under noise, control delay and faults.

    Parameters
    ----------
    settings : Settings
        ``[noise]``, ``[faults]``, ``[limits]`` and the step ``mpc.dt``.
    initial_states : ndarray, shape (n, 4)
        Nominal start states; initial placement noise is added.
    rng : numpy.random.Generator
        The run's random generator.
    input_filter : callable, optional
        See the module docstring.

    Attributes
    ----------
    state : ndarray, shape (n, 4)
        True states ``[x, y, theta, v]`` now.
    u_prev : ndarray, shape (n, 2)
        Inputs commanded at the last step (after delay and faults, before noise).
    """

    def __init__(
        self,
        settings: Settings,
        initial_states: np.ndarray,
        rng: np.random.Generator,
        input_filter: InputFilter | None = None,
        safety=None,
    ) -> None:
        n = initial_states.shape[0]
        for name in ("stop_robot", "slow_robot"):
            robot = getattr(settings.faults, name)
            if robot >= n:
                raise InputError(f"faults.{name}: robot {robot} does not exist in a team of {n} (0..{n - 1})")
        self.settings = settings
        self.rng = rng
        self.input_filter = input_filter
        self.safety = safety  # a SafetyLayer: the stopped robot brakes to rest (faults.stop_decel)
        noise = settings.noise
        self.state = np.array(initial_states, dtype=float)
        self.state[:, :2] += rng.normal(0.0, noise.initial_position_std, (n, 2))
        self.state[:, 2] += rng.normal(0.0, noise.initial_heading_std, n)
        self.u_prev = np.zeros((n, 2))
        # the control delay's inputs in flight, oldest at slot _delay_at[0] (core.sim_kernels.delay_inputs)
        self._delay = np.zeros((noise.control_delay_steps, n, 2))
        self._delay_at = np.zeros(1, dtype=np.int64)
        self._std = np.array([
            noise.measurement_position_std, noise.measurement_position_std,
            noise.measurement_heading_std, noise.measurement_speed_std,
        ])
        self._measure_noise = bool(np.any(self._std))
        self._actuation_std = float(noise.actuation_std)
        self._dt = float(settings.mpc.dt)
        # the stopped-robot fault can fire in this run (else its per-step checks are skipped)
        self._stop_fault = settings.faults.stop_robot >= 0

    @property
    def noise_arrays(self) -> tuple:
        """``(measurement std (4,), actuation std)`` as the compiled loop draws them (from :attr:`rng`)."""
        return self._std, self._actuation_std

    @property
    def delay_line(self) -> tuple:
        """``(line (d, n, 2), at (1,))`` of :func:`~formation_mpc.core.sim_kernels.delay_inputs`: the
        control delay's inputs in flight (``d = 0``: no delay)."""
        return self._delay, self._delay_at

    def measure(self) -> np.ndarray:
        """The states the controllers see: the true states plus measurement noise."""
        if not self._measure_noise:  # no draw at all: a noise-free run uses no random numbers
            return self.state.copy()
        # core.sim_kernels.measure_into's draws, in numpy: handing the generator to compiled code costs
        # about 5 us a call, a fifth of a step stepped in Python (tests/test_sim_kernels.py: bit for bit)
        return self.state + self.rng.normal(0.0, 1.0, self.state.shape) * self._std

    def _moved(self, applied: np.ndarray) -> np.ndarray:
        """The true states one step ``dt`` on under the ``applied`` inputs (n, 2), as a new array."""
        moved = np.empty(self.state.shape)
        team_step_states(self.state, applied, self._dt, moved)
        return moved

    def stopped_robot(self, t: float) -> int:
        """Index of the robot stopped by the fault at time ``t`` (s), or -1."""
        faults = self.settings.faults
        return faults.stop_robot if 0 <= faults.stop_robot and t >= faults.stop_time_s else -1

    def braking_inputs(self) -> np.ndarray:
        """Inputs that brake every robot at up to ``a_max`` and bring its yaw rate to 0
        (:func:`~formation_mpc.core.sim_kernels.braking_inputs`, the safety filter's backup policy)."""
        lim = self.settings.limits
        dt = self.settings.mpc.dt
        state = np.ascontiguousarray(self.state, dtype=float)
        u_prev = np.ascontiguousarray(self.u_prev, dtype=float)
        return braking_inputs(state, u_prev, lim.a_max, lim.domega_max * dt, dt)

    def advance(self, commanded: np.ndarray, t: float, measured: np.ndarray, braking: bool) -> np.ndarray:
        """Move the team one step ``dt`` under the ``commanded`` inputs (n, 2).

        The control delay holds commands back (not while braking), the input
        filter sees what reaches the actuators, actuation noise is added (not
        while braking), and a stopped robot stays where it is.

        Returns
        -------
        ndarray, shape (n, 2)
            The inputs the plant took (the log's inputs), before actuation noise.
        """
        u_now = commanded
        if not braking and self._delay.shape[0]:
            delayed = np.empty(u_now.shape)
            delay_inputs(self._delay, self._delay_at, np.ascontiguousarray(u_now, dtype=float), delayed)
            u_now = delayed
        if self.input_filter is not None:
            u_now = np.asarray(self.input_filter(t, measured, u_now.copy()), dtype=float)
        applied = u_now.copy()
        if self._actuation_std > 0 and not braking:  # core.sim_kernels.actuate_into's draws, in numpy
            applied += self.rng.normal(0.0, self._actuation_std, applied.shape)
        if self.safety is not None:
            if not self._stop_fault:  # no stopped robot in this run: the plain step
                self.state = self._moved(applied)
                self.u_prev = u_now
                return u_now
            stopped = self.safety.stop_fault(t, self.state, applied, self.u_prev)
            if stopped >= 0:
                u_now = u_now.copy()
                u_now[stopped] = applied[stopped]
            before = self.state.copy()
            self.state = self._moved(applied)
            self.safety.after_step(stopped, before, self.state)
            self.u_prev = u_now
            return u_now
        stopped = self.stopped_robot(t)
        if stopped >= 0:
            applied[stopped] = 0.0
            u_now = u_now.copy()
            u_now[stopped] = 0.0
            before = self.state[stopped].copy()
            self.state[stopped, 3] = 0.0
        self.state = self._moved(applied)
        if stopped >= 0:
            self.state[stopped] = before
            self.state[stopped, 3] = 0.0
        self.u_prev = u_now
        return u_now
