"""Whole runs of the six paper scenarios: bounds, shapes, the plant, the goal rule, solver failures.

Which scenarios reach their goal is not asserted here (the golden metrics test
holds that); every check below holds for any outcome.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_mpc.qp.problem import MpcProblem, QpSolution
from formation_mpc.settings.schema import paper_config
from formation_mpc.sim.metrics import run_metrics
from formation_mpc.sim.simulation import RunLog, Simulation
from formation_mpc.world.model import step
from formation_mpc.world.scenarios import PAPER_PATHS, Scenario, build_scenario
from problem_factory import dense_backend

SCENARIOS = [(strategy, path) for strategy in ("single", "dual") for path in PAPER_PATHS]
_RUNS: dict[tuple[str, str], tuple[Scenario, RunLog]] = {}


def paper_run(strategy: str, path: str) -> tuple[Scenario, RunLog]:
    """One full dense run per scenario, shared by the tests of this module."""
    key = (strategy, path)
    if key not in _RUNS:
        scenario = build_scenario(paper_config(strategy), path)
        _RUNS[key] = (scenario, Simulation(scenario, backend="dense").run())
    return _RUNS[key]


def assert_inputs_within_bounds(scenario: Scenario, log: RunLog) -> None:
    """Every applied input and every resulting speed respects the limits of eqs. 10-13."""
    lim = scenario.settings.limits
    dt = scenario.settings.mpc.dt
    a, omega = log.inputs[..., 0], log.inputs[..., 1]
    assert np.all(np.abs(a) <= lim.a_max + 1e-9)
    assert np.all(np.abs(omega) <= lim.omega_max + 1e-9)
    # the first input is measured against the zero input before the start
    omega_before = np.vstack([np.zeros((1, omega.shape[1])), omega[:-1]])
    assert np.all(np.abs(omega - omega_before) <= lim.domega_max * dt + 1e-9)
    v = log.states[..., 3]
    assert np.all(v >= lim.v_min - 1e-6) and np.all(v <= lim.v_max + 1e-6)


def goal_reached(scenario: Scenario, states: np.ndarray) -> bool:
    goals = np.array([track.goal for track in scenario.tracks])
    g = scenario.settings.goal
    close = np.hypot(*(states[:, :2] - goals).T) <= g.tolerance
    slow = np.abs(states[:, 3]) < g.stop_speed
    return bool(np.all(close & slow))


@pytest.mark.parametrize(("strategy", "path"), SCENARIOS)
def test_outcome_and_goal_rule(strategy: str, path: str) -> None:
    scenario, log = paper_run(strategy, path)
    s = scenario.settings
    assert log.outcome in {"goal", "timeout"}
    assert log.abort_reason is None
    reached = [goal_reached(scenario, x) for x in log.states[1:]]
    if log.outcome == "goal":
        # the run stops at the first step after which every robot is at its goal and slow
        assert reached[-1] and not any(reached[:-1])
        assert log.time_to_goal_s == pytest.approx(log.steps * s.mpc.dt)
    else:
        assert not any(reached)
        assert log.time_to_goal_s is None
        assert log.steps == math.floor(s.goal.max_time_s / s.mpc.dt + 1e-9)


@pytest.mark.parametrize(("strategy", "path"), SCENARIOS)
def test_log_shapes_are_consistent(strategy: str, path: str) -> None:
    scenario, log = paper_run(strategy, path)
    steps, n, horizon = log.steps, scenario.formation.size, scenario.settings.mpc.horizon
    assert steps > 0 and n == 4
    assert log.t.shape == (steps + 1,)
    np.testing.assert_allclose(np.diff(log.t), scenario.settings.mpc.dt, rtol=1e-9)
    assert log.t[0] == 0.0
    assert log.states.shape == (steps + 1, n, 4)
    assert log.inputs.shape == (steps, n, 2)
    assert log.references.shape == (steps, n, 4)
    assert log.predictions.shape == (steps, n, horizon + 1, 4)
    for name in ("progress", "step_times_s", "iterations", "fallbacks"):
        assert getattr(log, name).shape == (steps, n), name
    assert np.all(np.isfinite(log.states)) and np.all(np.isfinite(log.inputs))
    # every robot step solved between 1 and max_iterations QPs, and each was timed
    assert np.all(log.iterations >= 1)
    assert np.all(log.iterations <= scenario.settings.mpc.max_iterations)
    assert log.qp_times_s.shape == (int(log.iterations.sum()),)
    # the nearest-sample search never looks back
    assert np.all(np.diff(log.progress, axis=0) >= 0)
    # each prediction starts at the state the robot planned from
    np.testing.assert_array_equal(log.predictions[:, :, 0, :], log.states[:-1])


@pytest.mark.parametrize(("strategy", "path"), SCENARIOS)
def test_applied_inputs_respect_the_bounds(strategy: str, path: str) -> None:
    scenario, log = paper_run(strategy, path)
    assert_inputs_within_bounds(scenario, log)


@pytest.mark.parametrize(("strategy", "path"), SCENARIOS)
def test_states_are_the_model_step_of_the_logged_inputs(strategy: str, path: str) -> None:
    scenario, log = paper_run(strategy, path)
    np.testing.assert_array_equal(log.states[0], scenario.initial_states)
    dt = scenario.settings.mpc.dt
    for k in range(log.steps):
        np.testing.assert_array_equal(log.states[k + 1], step(log.states[k], log.inputs[k], dt))


class FailingBackend:
    """Solves like the dense backend for its first ``good_calls`` solves, then always fails."""

    name = "failing"
    fast = False

    def __init__(self, good_calls: int) -> None:
        self.good_calls = good_calls
        self.calls = 0
        self.failed_calls = 0
        self._dense = dense_backend(False)

    def solve(self, problem: MpcProblem) -> QpSolution:
        self.calls += 1
        if self.calls <= self.good_calls:
            return self._dense.solve(problem)
        self.failed_calls += 1
        return QpSolution(u=None, status="stub_failure", solve_time_s=1e-6, iterations=3)


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_forced_solver_failure_brakes_to_a_stop(strategy: str) -> None:
    scenario = build_scenario(paper_config(strategy), "straight")
    s = scenario.settings
    dt, horizon, a_max = s.mpc.dt, s.mpc.horizon, s.limits.a_max
    backends = [FailingBackend(good_calls=60) for _ in range(scenario.formation.size)]
    log = Simulation(scenario, duration_s=4.0, backends=backends).run()

    assert log.outcome == "timeout"
    assert log.steps == 80
    assert log.qp_failures == sum(b.failed_calls for b in backends)
    assert all(b.failed_calls > 0 for b in backends)
    metrics = run_metrics(log, scenario, "failing")
    assert metrics["solver_failures"] == int(log.fallbacks.sum()) > 0
    assert_inputs_within_bounds(scenario, log)
    for i in range(scenario.formation.size):
        fell_back = np.flatnonzero(log.fallbacks[:, i])
        onset = int(fell_back[0])
        # once the solver is dead, every later step falls back
        np.testing.assert_array_equal(fell_back, np.arange(onset, log.steps))
        v_onset = log.states[onset, i, 3]
        assert v_onset > 0.5, "the robot should be moving when its solver dies"
        # shifted plans for T - 1 steps (at most a_max each), then braking at a_max
        worst_speed = v_onset + (horizon - 1) * a_max * dt
        stopped_by = onset + (horizon - 1) + math.ceil(worst_speed / (a_max * dt) - 1e-9) + 1
        assert stopped_by < log.steps
        np.testing.assert_allclose(log.states[stopped_by:, i, 3], 0.0, atol=1e-9)
        np.testing.assert_allclose(log.states[stopped_by:, i, :2] - log.states[-1, i, :2], 0.0, atol=1e-9)
    # the braking inputs are a = -v / dt clipped to a_max: speed never rises while braking
    braking_from = int(np.max(np.argmax(log.fallbacks, axis=0))) + horizon - 1
    assert np.all(np.diff(log.states[braking_from:, :, 3], axis=0) <= 1e-12)


def test_solver_dead_from_the_start_keeps_the_team_at_rest() -> None:
    scenario = build_scenario(paper_config("single"), "turn")
    backends = [FailingBackend(good_calls=0) for _ in range(scenario.formation.size)]
    log = Simulation(scenario, duration_s=0.5, backends=backends).run()
    assert log.steps == 10
    assert log.fallbacks.all()
    assert log.qp_failures == log.steps * scenario.formation.size
    np.testing.assert_array_equal(log.iterations, 1)
    np.testing.assert_allclose(log.inputs, 0.0, atol=0)
    np.testing.assert_array_equal(log.states[-1], scenario.initial_states)
