"""The run's log: arrays preallocated for the longest run, written one step at a time."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_mpc.control.team import TeamPlan


@dataclass
class RunLog:
    """Everything a run recorded, one entry per control step.

    Attributes
    ----------
    t : ndarray, shape (S + 1,)
        Time of each state (s); ``t[0] = 0``.
    states : ndarray, shape (S + 1, n, 4)
        Robot states ``[x, y, theta, v]`` at each time.
    inputs : ndarray, shape (S, n, 2)
        Applied inputs ``[a, omega]``.
    references : ndarray, shape (S, n, 4)
        First reference state of each robot's horizon.
    predictions : ndarray, shape (S, n, T + 1, 4)
        Each robot's predicted trajectory.
    progress : ndarray, shape (S, n)
        Nearest sample index of each robot on its own path.
    step_times_s : ndarray, shape (S, n)
        Wall time of each robot's control step (s).
    iterations : ndarray, shape (S, n)
        QP solves per robot step.
    fallbacks : ndarray, shape (S, n)
        True where a robot used a fallback plan.
    qp_times_s : ndarray, shape (Q,)
        Time of every QP solve (s).
    qp_failures : int
        QP solves that failed.
    outcome : str
        ``"goal"``, ``"timeout"``, ``"aborted"`` or ``"collision"``.
    abort_reason : str or None
        Why the run was aborted.
    time_to_goal_s : float or None
        Simulated time when every robot had reached its goal (s), outcome ``goal`` only.
    goal_reached_s : float or None
        The same time whatever the outcome (a run that went on after a contact,
        ``safety.stop_on_contact = false``, ends ``collision`` but may reach it).
    wall_time_s : float
        Wall time of the whole simulation (s).
    modes : ndarray, shape (S,)
        Strategy graph in force at each step (``"single"`` or ``"dual"``).
    blend : ndarray, shape (S,)
        Weight of the single-leader graph at each step (0 to 1).
    mode_switches : int
        Number of hybrid mode switches.
    sim_step_times_s : ndarray, shape (S,)
        Wall time of each pass of the loop, the whole team (s).
    """

    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    references: np.ndarray
    predictions: np.ndarray
    progress: np.ndarray
    step_times_s: np.ndarray
    iterations: np.ndarray
    fallbacks: np.ndarray
    qp_times_s: np.ndarray
    qp_failures: int
    outcome: str
    abort_reason: str | None
    time_to_goal_s: float | None
    wall_time_s: float
    modes: np.ndarray | None = None
    blend: np.ndarray | None = None
    mode_switches: int = 0
    sim_step_times_s: np.ndarray | None = None
    goal_reached_s: float | None = None

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return int(self.inputs.shape[0])


class Recorder:
    """Preallocated arrays for up to ``max_steps`` steps of a team of ``n`` robots.

    Parameters
    ----------
    max_steps : int
        Longest run in steps.
    initial_states : ndarray, shape (n, 4)
        States at ``t = 0``.
    horizon : int
        Prediction horizon ``T``.
    """

    def __init__(self, max_steps: int, initial_states: np.ndarray, horizon: int) -> None:
        n = initial_states.shape[0]
        self.steps = 0
        # one row of floats per step (the plan, the inputs taken, the states after: row k + 1 holds
        # the states after step k, row 0 the initial ones) and one of ints, so that the compiled
        # step copies a step into three arrays (record_step); the log's arrays are views of them
        plan_shapes = ((n, 2), (n, 4), (n, horizon + 1, 4), (n,))
        self.rows = np.empty((max_steps + 1, sum(map(_size, plan_shapes)) + 6 * n))
        self.planned, self.references, self.predictions, self.step_times_s, self.inputs, self.states = \
            _blocks(self.rows, (*plan_shapes, (n, 2), (n, 4)))
        self.planned, self.references, self.predictions, self.step_times_s, self.inputs = (
            a[:max_steps] for a in (self.planned, self.references, self.predictions, self.step_times_s,
                                    self.inputs))
        self.states[0] = initial_states
        self.int_rows = np.empty((max_steps, 2 * n), dtype=np.int64)
        self.iterations, self.progress = _blocks(self.int_rows, ((n,), (n,)))
        self.fallbacks = np.empty((max_steps, n), dtype=bool)
        self.modes = np.empty(max_steps, dtype=object)
        self.blend = np.empty(max_steps)
        self.sim_step_times_s = np.empty(max_steps)
        self._qp_times: list = []  # every step's list of QP times (s), joined by log()
        self.qp_failures = 0
        self._row: TeamPlan | None = None
        # the plan of a step recorded by the compiled loop step (core.sim_kernels.record_step), its
        # floats in one buffer laid out as the start of a row
        buffer = np.empty(sum(map(_size, plan_shapes)))
        inputs, references, predictions, step_times = (a[0] for a in _blocks(buffer[None], plan_shapes))
        self.scratch = TeamPlan(
            inputs=inputs, references=references, predictions=predictions, step_times_s=step_times,
            iterations=np.zeros(n, dtype=np.int64), fallbacks=np.zeros(n, dtype=bool), qp_times_s=[],
            qp_failures=0,
        )
        self.row_arrays = (buffer, self.scratch.iterations, self.scratch.fallbacks)
        self.log_arrays = (self.rows, self.int_rows, self.fallbacks)

    def next_plan(self) -> TeamPlan:
        """The one :class:`TeamPlan` a planner writes every step into, emptied of QP times and failures.

        Its arrays are copied into the log's row by
        :func:`~formation_mpc.core.sim_kernels.record_step` (with the inputs taken,
        the states after and the progress); :meth:`recorded` then adds the rest.
        """
        plan = self.scratch
        plan.qp_times_s = []
        plan.qp_failures = 0
        return plan

    def recorded(self, mode: str, blend: float, wall_s: float, plan: TeamPlan | None = None) -> None:
        """Finish the row of ``plan`` (default :meth:`next_plan`'s): mode, blend, times; one step more."""
        k = self.steps
        plan = self.scratch if plan is None else plan
        self.modes[k] = mode
        self.blend[k] = blend
        self.sim_step_times_s[k] = wall_s
        self._qp_times.append(plan.qp_times_s)
        self.qp_failures += plan.qp_failures
        self.steps = k + 1

    def recorded_steps(self, first: int, last: int, mode: str, blend: float, records: tuple) -> None:
        """Finish the rows ``first`` to ``last - 1`` that the compiled loop wrote; ``last`` steps then.

        ``records`` are :func:`~formation_mpc.sim.run_kernel.run_steps`'s: each
        step's time (s), its team step's time (s), QPs solved and failed; a
        step's QP times are its team step's time shared among its QPs, as
        :meth:`TeamCore.plan` shares it.
        """
        step_s, team_s, qps, failed = records[:4]
        self.modes[first:last] = mode
        self.blend[first:last] = blend
        self.sim_step_times_s[first:last] = step_s[first:last]
        counts = qps[first:last]
        self._qp_times.append(np.repeat(team_s[first:last] / np.maximum(counts, 1), counts))
        self.qp_failures += int(failed[first:last].sum())
        self.steps = last

    def plan_row(self) -> TeamPlan:
        """A :class:`TeamPlan` whose arrays are the log's rows of the next step (not yet written).

        A planner that fills every entry of it (``TeamPlanner.plan(..., out=)``)
        writes the log directly: :meth:`record` of this plan copies only what
        the plan does not hold (the inputs taken, the states, the times). Its
        ``inputs`` are the planned inputs, kept apart from the inputs the plant
        took.
        """
        k = self.steps
        self._row = TeamPlan(
            inputs=self.planned[k], references=self.references[k], predictions=self.predictions[k],
            step_times_s=self.step_times_s[k], iterations=self.iterations[k], fallbacks=self.fallbacks[k],
            qp_times_s=[], qp_failures=0,
        )
        return self._row

    def record(
        self,
        plan: TeamPlan,
        inputs: np.ndarray,
        states: np.ndarray,
        progress: np.ndarray,
        mode: str,
        blend: float,
        wall_s: float,
    ) -> None:
        """Write one step: the team's plan, the inputs taken, the states after and the loop's wall time."""
        k = self.steps
        self.states[k + 1] = states
        self.inputs[k] = inputs
        if plan is not self._row:  # (the row of plan_row() is written already)
            self.planned[k] = plan.inputs
            self.references[k] = plan.references
            self.predictions[k] = plan.predictions
            self.step_times_s[k] = plan.step_times_s
            self.iterations[k] = plan.iterations
            self.fallbacks[k] = plan.fallbacks
        self._row = None
        self.progress[k] = progress
        self.recorded(mode, blend, wall_s, plan)

    def log(
        self,
        dt: float,
        outcome: str,
        abort_reason: str | None,
        time_to_goal_s: float | None,
        wall_time_s: float,
        mode_switches: int,
    ) -> RunLog:
        """The :class:`RunLog` of the steps recorded so far (copies, so recording may go on)."""
        s = self.steps
        return RunLog(
            t=np.round(np.arange(s + 1) * dt, 9),
            states=self.states[: s + 1].copy(),
            inputs=self.inputs[:s].copy(),
            references=self.references[:s].copy(),
            predictions=self.predictions[:s].copy(),
            progress=self.progress[:s].copy(),
            step_times_s=self.step_times_s[:s].copy(),
            iterations=self.iterations[:s].copy(),
            fallbacks=self.fallbacks[:s].copy(),
            qp_times_s=_joined(self._qp_times),
            qp_failures=self.qp_failures,
            outcome=outcome,
            abort_reason=abort_reason,
            time_to_goal_s=time_to_goal_s,
            wall_time_s=wall_time_s,
            modes=self.modes[:s].copy(),
            blend=self.blend[:s].copy(),
            mode_switches=mode_switches,
            sim_step_times_s=self.sim_step_times_s[:s].copy(),
        )


def _joined(parts: list) -> np.ndarray:
    """The QP times of every step (lists or arrays, s) as one float array."""
    return np.concatenate([np.asarray(p, dtype=float) for p in parts]) if parts else np.zeros(0)


def _size(shape: tuple[int, ...]) -> int:
    return math.prod(shape)


def _blocks(rows: np.ndarray, shapes: tuple[tuple[int, ...], ...]) -> list[np.ndarray]:
    """Views of consecutive column blocks of ``rows`` (R, W), block ``b`` as (R, *shapes[b])."""
    out, start = [], 0
    for shape in shapes:
        block = rows[:, start : start + _size(shape)].reshape(rows.shape[0], *shape)
        if not np.may_share_memory(block, rows):  # (reshaping a block of whole rows never copies)
            raise AssertionError("a log block is not a view of its rows")
        out.append(block)
        start += _size(shape)
    return out
