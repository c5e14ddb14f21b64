"""Algorithm 1 as a loop: measure, every robot plans, the plant advances, the step is logged.

The pieces: :class:`~formation_mpc.control.team.TeamPlanner` plans the team
(leaders first, shared predictions), :class:`~formation_mpc.sim.plant.Plant`
holds the true states with noise, delay, faults and the optional input filter,
:class:`~formation_mpc.sim.recorder.Recorder` writes the log into preallocated
arrays. :class:`Simulation` steps them and decides when a run ends.

Stepping API::

    sim = Simulation(scenario, controllers={3: MyController()})
    state = sim.reset(seed=1)          # TeamState at t = 0
    while not sim.done:
        state = sim.step()             # TeamState after one control step
    log = sim.log()                    # the RunLog so far (run() returns it too)
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from formation_mpc.control.hybrid import as_array, from_array, mode_params
from formation_mpc.control.protocol import Controller
from formation_mpc.control.team import TeamPlanner
from formation_mpc.core.clock import clock_available
from formation_mpc.qp import Backend, StateTerms, make_backend
from formation_mpc.sim.ekf import make_estimator
from formation_mpc.sim.plant import InputFilter, Plant
from formation_mpc.sim.recorder import Recorder, RunLog
from formation_mpc.sim.safety_layer import SafetyLayer
from formation_mpc.world.scenarios import Scenario

__all__ = ["RunLog", "Simulation", "TeamState"]


@dataclass(frozen=True)
class TeamState:
    """The team after a step (or at the start).

    Attributes
    ----------
    t : float
        Simulated time (s).
    states : ndarray, shape (n, 4)
        True states ``[x, y, theta, v]`` (m, m, rad, m/s).
    inputs : ndarray, shape (n, 2)
        Inputs ``[a, omega]`` the plant took in the step that led here
        (zeros at the start).
    done : bool
        True when the run has ended.
    outcome : str or None
        ``"goal"``, ``"timeout"``, ``"aborted"`` or ``"collision"`` once done, else None.
    """

    t: float
    states: np.ndarray
    inputs: np.ndarray
    done: bool
    outcome: str | None


class Simulation:
    """A formation run that can be stepped or run to the end.

    Parameters
    ----------
    scenario : Scenario
        Paths, formation, strategy and settings.
    backend : str
        Solver backend name for every robot (``"dense"`` or ``"cvxpy"``).
    duration_s : float, optional
        Cap on simulated time (s); the run ends as ``timeout`` there.
    backends : list of Backend, optional
        Ready backend instances, one per robot (overrides ``backend``).
    seed : int, optional
        Seed of the run's one random generator (noise); a run is reproducible
        from it.
    controllers : mapping of int to Controller, optional
        Robots driven by a user's own controller instead of the MPC (see
        :mod:`formation_mpc.control.protocol` for the exact signature).
    input_filter : callable, optional
        ``input_filter(t, measured, inputs) -> inputs`` between the
        controllers and the plant (see :mod:`formation_mpc.sim.plant`).

    Attributes
    ----------
    compiled_loop : bool
        True (the default): a plain run on the compiled core (no
        input filter or override of :meth:`measure`) runs its steps in one compiled call
        each until something needs deciding
        (:mod:`formation_mpc.sim.run_kernel`). Set False to run every step in
        Python (the same results; to record or time each team-step call).
    """

    def __init__(
        self,
        scenario: Scenario,
        backend: str = "dense",
        duration_s: float | None = None,
        backends: list[Backend] | None = None,
        seed: int | None = None,
        controllers: Mapping[int, Controller] | None = None,
        input_filter: InputFilter | None = None,
    ) -> None:
        self.scenario = scenario
        s = scenario.settings
        self.settings = s
        self.backend_name = backend
        self._backends = backends
        self._user = dict(controllers or {})
        self.input_filter = input_filter
        # set False before a step to run every step in Python (to record or time the team step's calls)
        self.compiled_loop = True
        self.max_time_s = s.goal.max_time_s if duration_s is None else min(duration_s, s.goal.max_time_s)
        self.max_steps = int(np.floor(self.max_time_s / s.mpc.dt + 1e-9))
        self._goals = np.array([tr.goal for tr in scenario.tracks])
        self._last_index = np.array([tr.last_index for tr in scenario.tracks])
        pairs = scenario.formation.side_pairs
        self._nominal = np.array([scenario.formation.nominal_distance(i, j) for i, j in pairs])
        self._side = (np.array([p[0] for p in pairs], dtype=int), np.array([p[1] for p in pairs], dtype=int))
        self.reset(seed)

    # -- stepping --------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> TeamState:
        """Start the run over from ``t = 0`` with a fresh generator seeded by ``seed``.

        Controllers, backends' workspaces, plant and log start afresh (the
        backend instances passed in are reused).
        """
        sc = self.scenario
        s = self.settings
        n = sc.formation.size
        self.rng = np.random.default_rng(seed)
        self.safety = SafetyLayer(sc)
        chosen = self.input_filter or (
            lambda t, measured, u: self.safety.filter(measured, u, self.plant.u_prev)
        )
        self.plant = Plant(s, sc.initial_states, self.rng, chosen, self.safety)
        self.estimator = make_estimator(s)  # None unless [estimator] enabled
        backends = self._backends or [make_backend(self.backend_name) for _ in range(n)]
        self.team = TeamPlanner(sc, backends, self.plant.state.copy(), self._user)
        # a braking team runs on past the time cap until it is at rest
        rest = int(np.ceil(2.0 * max(s.limits.v_max, -s.limits.v_min) / (s.limits.a_max * s.mpc.dt))) + 10
        self._rest = rest
        self.recorder = Recorder(self.max_steps + rest, self.plant.state, s.mpc.horizon)
        self.outcome: str | None = None
        self.abort_reason: str | None = None
        self.time_to_goal_s: float | None = None
        self.goal_reached_s: float | None = None
        self._touched: str | None = None  # the first contact of a run that goes on through it
        self.braking = False
        self._end = "aborted"
        self.wall_time_s = 0.0
        self._t = 0.0  # round(recorder.steps * dt, 9), kept by _advance
        self._plain = self._plain_step_data()
        self._filter: tuple | None = None  # the safety layer's filter_arguments, at the first compiled step
        self._no_hybrid: tuple | None = None  # run_steps' hybrid tuple when the strategy is not hybrid
        self._mode_params: np.ndarray | None = None  # and the mode rule's parameters when it is
        # the graph in force and its blend, fixed unless the strategy is hybrid
        self._mode = None if self.team.hybrid is not None else (self.team.mode, self.team.blend)
        return self.team_state(np.zeros((n, 2)))

    @property
    def done(self) -> bool:
        """True when the run has ended (goal, aborted or timeout)."""
        return self.outcome is not None

    @property
    def t(self) -> float:
        """Simulated time now (s)."""
        return self._t

    def team_state(self, inputs: np.ndarray) -> TeamState:
        """The team now, with the ``inputs`` (n, 2) of the last step."""
        return TeamState(
            t=self.t, states=self.plant.state.copy(), inputs=inputs.copy(), done=self.done,
            outcome=self.outcome,
        )

    def step(self) -> TeamState:
        """Advance the team one control step; the run's end is decided here.

        Raises
        ------
        RuntimeError
            When the run is already done (call :meth:`reset`).
        """
        return self.team_state(self._advance())

    def run(self) -> RunLog:
        """Step until every robot is at its goal, the run is aborted or time runs out; the log."""
        while self.outcome is None:
            self._advance(self.max_steps)
        return self.log()

    def _plain_step_data(self) -> tuple | None:
        """What the compiled loop (:meth:`_advance_compiled`) reuses every call, or None when the run
        needs the step in Python.

        A plain run has no user input filter, no user controller (Python's ``act``; the team
        step is still the compiled core's) and no override of :meth:`measure` (a subclass's
        steps in Python): the measured states are the true ones plus measurement noise (the
        ``[estimator]``'s estimate of them when it is on), the filter acts on the
        plan held back by the control delay, its inputs plus actuation noise
        (a stopped robot's overridden) move the plant, and the compiled loop
        draws that noise from the run's generator, holds the delay's inputs in
        flight and applies the fault as the plant would
        (:mod:`formation_mpc.sim.run_kernel`).
        """
        s = self.settings
        if self.input_filter is not None or type(self).measure is not Simulation.measure or self.team.user:
            return None
        if not clock_available():
            return None
        fa = s.faults
        ends = np.array([s.goal.stop_speed, fa.squeeze_clearance_m, fa.break_tolerance_m, fa.gap_speed_mps])
        monitor = self.safety.monitor
        rec = self.recorder
        n = self.scenario.formation.size
        from formation_mpc.sim.run_kernel import step_records

        buffers = (np.zeros((n, 4)), np.zeros((n, 2)), step_records(rec.rows.shape[0], n))
        # the noise, the applied inputs' buffer, the delay line and the delayed inputs' buffer
        noise = (*self.plant.noise_arrays, np.zeros((n, 2)), *self.plant.delay_line, np.zeros((n, 2)))
        # the stopped-robot fault: its first step, its robot, the safety layer's data, and buffers for the
        # inputs taken and the robot's state before a step
        fault = (self._fault_step(), fa.stop_robot, *self.safety.stop_fault_data(), np.zeros((n, 2)),
                 np.zeros(4))
        plain = (float(s.mpc.dt), (monitor.watch, monitor.book), ends, rec.row_arrays, rec.log_arrays)
        if self.estimator is None:
            estimator = (0, np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(1, dtype=np.int64), np.zeros(3),
                         np.zeros((4, 4)), np.zeros((3, 4, 4)))
        else:
            estimator = (1, *self.estimator.arrays(n))
        return (plain, noise, fault, estimator), buffers

    def _fault_step(self) -> int:
        """The first step index ``k`` at which the stopped-robot fault acts: the first whose time
        ``round(k dt, 9)`` (:meth:`_advance`'s) reaches ``faults.stop_time_s``; -1 without the fault."""
        fa, dt = self.settings.faults, self.settings.mpc.dt
        if fa.stop_robot < 0:
            return -1
        k = max(int(fa.stop_time_s / dt) - 2, 0)
        while round(k * dt, 9) < fa.stop_time_s:
            k += 1
        return k

    def _compiled(self) -> bool:
        """Whether the next step runs in the compiled loop: a plain run, not braking, planned on the core,
        and no :meth:`measure` of this instance's own (one set on it after the reset, say) to call."""
        return (
            self._plain is not None and not self.braking and self.compiled_loop and self.team._use_core()
            and "measure" not in self.__dict__
        )

    def _advance_compiled(self, limit: int) -> np.ndarray:
        """Up to ``limit`` steps of a plain run in one compiled call
        (:func:`~formation_mpc.sim.run_kernel.run_steps`), stopping at the first step with something
        to decide; the inputs (n, 2) the last step took.

        A hybrid team's mode is updated here for the first step and in the loop for the next
        ones, which stops before a step whose mode or blend changes (:func:`run_steps`): the
        coupling table follows the blend, so a transition steps one step a call.
        """
        from formation_mpc.sim.run_kernel import run_steps

        start = time.perf_counter()
        recorder, plant, team, safety = self.recorder, self.plant, self.team, self.safety
        if team.hybrid is not None:
            team.update_mode()
        mode, blend = self._mode or (team.mode, team.blend)
        (plain, noise, fault, estimator), (measured, u_prev, records) = self._plain
        first = recorder.steps
        last = min(first + limit, self.max_steps)
        u_prev[:] = plant.u_prev
        out = recorder.next_plan()
        assert team.core is not None
        hybrid = self._hybrid_arguments()
        plan = (team.core.arguments(measured, u_prev, out), (out.fallbacks, out.step_times_s), hybrid)
        if self._filter is None:
            self._filter = safety.filter_arguments()
        moved = (*plain, plant.state, noise, fault, estimator)
        k, decide = run_steps(first, last, plan, self._filter, moved, records, plant.rng)
        if team.hybrid is not None:  # the steps the loop ran moved the time since the last switch on
            team.hybrid = from_array(hybrid[1])
        recorder.recorded_steps(first, k, mode, blend, records)
        safety.filtered_steps(records[8][first:k], records[4:7], first, u_prev)
        plant.u_prev = u_prev.copy()
        team.measured = measured.copy()
        self._t = t = round(k * self.settings.mpc.dt, 9)
        if decide:
            self._decide_end(t)
        self._end_at_cap(k)
        self.wall_time_s += time.perf_counter() - start
        return plant.u_prev

    def _hybrid_arguments(self) -> tuple:
        """:func:`run_steps`'s ``hybrid`` tuple: the team's mode now (after this step's update) and what
        the loop steps it with; off (zero-sized) unless the strategy is hybrid."""
        team = self.team
        if team.hybrid is None:
            if self._no_hybrid is None:
                self._no_hybrid = (0, np.zeros(4), np.zeros(4), np.zeros(0), np.zeros(0, dtype=np.int64), 0,
                                   np.zeros(4))
            return self._no_hybrid
        if self._mode_params is None:
            self._mode_params = mode_params(self.settings.strategy)
        curvature, front, ahead = team.mode_lookahead()
        return (1, as_array(team.hybrid), np.zeros(4), curvature, front, ahead, self._mode_params)

    def _advance(self, limit: int = 1) -> np.ndarray:
        """Up to ``limit`` control steps of :meth:`step` (one unless the compiled loop runs), without the
        :class:`TeamState`; the inputs (n, 2) the last step took."""
        if self.outcome is not None:
            raise RuntimeError("the run has ended; call reset() to start again")
        if self._compiled():
            return self._advance_compiled(limit)
        start = time.perf_counter()
        recorder, plant, monitor, team = self.recorder, self.plant, self.safety.monitor, self.team
        t_now = self._t
        measured = self.measure()
        monitor.observe(measured)
        braking = self.braking
        plan = team.plan(measured, plant.u_prev, t_now, solve=not braking, out=recorder.plan_row())
        commanded = plant.braking_inputs() if braking else plan.inputs
        inputs = plant.advance(commanded, t_now, measured, braking)
        if self.estimator is not None:  # odometry: the inputs the robots commanded
            self.estimator.predict(inputs)
        monitor.expect(measured, self.safety.commanded(inputs))
        wall = time.perf_counter() - start
        recorder.record(plan, inputs, plant.state, team.nearest, team.mode, team.blend, wall)
        self._t = round(recorder.steps * self.settings.mpc.dt, 9)
        self._decide_end(self._t)
        self._end_at_cap(recorder.steps)
        self.wall_time_s += time.perf_counter() - start
        return inputs

    def _end_at_cap(self, steps: int) -> None:
        """End a run still going after ``steps`` steps at its cap (plus the braking rest): timeout, or
        collision when bodies touched on the way."""
        if self.outcome is None and steps >= self.max_steps + (self._rest if self.braking else 0):
            self.outcome = "timeout" if self._touched is None else "collision"

    def log(self) -> RunLog:
        """The :class:`RunLog` of the steps so far (outcome ``"timeout"`` while still running)."""
        hybrid = self.team.hybrid
        log = self.recorder.log(
            self.settings.mpc.dt, self.outcome or "timeout", self.abort_reason, self.time_to_goal_s,
            self.wall_time_s, 0 if hybrid is None else hybrid.switches,
        )
        log.goal_reached_s = self.goal_reached_s
        return self.safety.annotate(log)

    def _decide_end(self, t: float) -> None:
        """Goal, abort after braking to rest, or start braking on a formation break, at ``t`` (s)."""
        s = self.settings
        state = self.plant.state
        monitor = self.safety.monitor
        scan = monitor.scan(state)  # one pass over the team for every check below
        speed = scan[6]  # the largest |v| (m/s)
        if self.braking:
            contact = monitor.contact(state, t, scan) if self._end != "collision" else None
            if contact is not None:
                self._end, self.abort_reason = contact.outcome, contact.reason
            if speed < 1e-3:
                self.outcome = self._end if self._touched is None else "collision"
            return
        if speed < s.goal.stop_speed:  # (cheap first: a moving team is not at its goal)
            at_goal = np.hypot(*(state[:, :2] - self._goals).T) <= s.goal.tolerance
            # ... having come along the path: a closed loop's robots start at their goals
            travelled = 2 * self.team.nearest >= self._last_index
            if np.all(at_goal & travelled):
                self.goal_reached_s = t
                if self._touched is None:
                    self.outcome, self.time_to_goal_s = "goal", t
                else:  # bodies touched on the way: a collision, never a success
                    self.outcome = "collision"
                return
        if not s.safety.stop_on_contact and self._touched is None:
            contact = monitor.contact(state, t, scan)
            if contact is not None:
                self._touched = self.abort_reason = contact.reason.replace(
                    "all robots braked", "the run went on (safety.stop_on_contact = false)"
                )
        event = monitor.check(state, t, contacts=s.safety.stop_on_contact, scan=scan)
        if event is not None:
            self.braking, self._end, self.abort_reason = True, event.outcome, event.reason

    # -- what the pieces hold, for tests and tools ------------------------------------------

    def measure(self) -> np.ndarray:
        """The states the controllers see now (:meth:`Plant.measure`), filtered if ``[estimator]`` is on."""
        z = self.plant.measure()
        return z if self.estimator is None else self.estimator.correct(z)

    @property
    def controllers(self) -> list:
        """Every robot's MPC controller (robots driven by a user controller keep an unused one)."""
        return self.team.controllers

    @property
    def state(self) -> np.ndarray:
        """True states (n, 4) now."""
        return self.plant.state

    @property
    def u_prev(self) -> np.ndarray:
        """Inputs (n, 2) the plant took at the last step."""
        return self.plant.u_prev

    @property
    def measured(self) -> np.ndarray:
        """The states (n, 4) the controllers saw at this step."""
        return self.team.measured

    @measured.setter
    def measured(self, value: np.ndarray) -> None:
        self.team.measured = value

    def unlock_gap(self, robot: int, leader: int) -> float:
        """See :meth:`TeamPlanner.unlock_gap`."""
        return self.team.unlock_gap(robot, leader)

    def robot_terms(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """See :meth:`TeamPlanner.robot_terms`."""
        return self.team.robot_terms(i)

    def robot_terms_reference(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """See :meth:`TeamPlanner.robot_terms_reference`."""
        return self.team.robot_terms_reference(i)
