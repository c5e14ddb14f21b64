"""The compiled loop of a plain run (sim/run_kernel.py) against the same run stepped in Python.

Truth: ``Simulation.compiled_loop = False`` runs every step through
``Simulation._advance`` in Python (the team planned by ``TeamPlanner.plan``,
the filter by ``SafetyLayer.filter``, the plant by ``Plant.advance``, the
monitor and the end checks at every step). Every array of the two logs must be
equal bit for bit; only the timings differ.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from formation_mpc.core.clock import clock_available, clock_buffer, now_s
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario

FIELDS = ("t", "states", "inputs", "references", "predictions", "progress", "iterations", "fallbacks",
          "qp_failures", "outcome", "abort_reason", "time_to_goal_s", "goal_reached_s", "modes", "blend",
          "mode_switches", "nominal_inputs", "filter_infeasible", "radii")

pytestmark = pytest.mark.skipif(not clock_available(), reason="no clock_gettime: every step runs in Python")


def _scenario(strategy: str, path: str, overrides: list[str] | None = None):
    return build_scenario(resolve_settings(strategy, None, overrides or []), path)


def _differences(a, b) -> list[str]:  # noqa: ANN001
    out = []
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            same = x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype != object)
        else:
            same = x == y
        if not same:
            out.append(name)
    return out


def _stepped_in_python(scenario, **kwargs):  # noqa: ANN001, ANN003, ANN202
    sim = Simulation(scenario, **kwargs)
    sim.compiled_loop = False
    return sim.run(), sim


CASES = [
    ("dual", "curved", []),  # the filter changes the inputs at about 24 steps
    ("dual", "turn", []),
    ("single", "turn", []),
    ("dual", "curved", ["safety.filter=false"]),
    ("dual", "curved", ["safety.avoidance=false"]),
    ("dual", "curved", ["safety.stop_on_contact=false"]),
    # a formation break: the team brakes (the Python step) after the compiled steps
    ("dual", "turn", ["faults.break_tolerance_m=0.02"]),
    # hybrid: the mode steps in the loop, which returns before a step whose mode or blend changes
    ("hybrid", "composite", []),
    ("hybrid", "curved", ["strategy.hybrid_blend_s=0"]),  # a switch takes the other graph at once
    ("hybrid", "turn", ["estimator.enabled=true", "noise.measurement_position_std=0.01"]),
    # noise: the loop draws it from the run's generator as the plant does; the filter acts on
    # the safety layer's estimate
    ("dual", "curved", ["noise.measurement_position_std=0.01"]),
    ("dual", "turn", ["noise.actuation_std=0.1"]),
    ("dual", "curved", ["noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.01",
                        "noise.measurement_speed_std=0.02", "noise.actuation_std=0.05"]),
    ("single", "curved", ["noise.measurement_position_std=0.01", "safety.filter=false"]),
    # the control delay: the filter acts on the plan of d steps ago, from the plant's own line
    ("dual", "curved", ["noise.control_delay_steps=2", "noise.measurement_position_std=0.01"]),
    ("dual", "turn", ["noise.control_delay_steps=1"]),
    # a stopped robot: it brakes at faults.stop_decel from faults.stop_time_s, or stops at once
    ("dual", "curved", ["faults.stop_robot=2", "faults.stop_time_s=3.0"]),
    ("dual", "curved", ["faults.stop_robot=1", "faults.stop_time_s=2.5", "faults.stop_decel=0.0",
                        "safety.stop_on_contact=false"]),
    ("dual", "turn", ["faults.stop_robot=0", "faults.stop_time_s=1.07", "noise.actuation_std=0.05"]),
    # the [estimator]: the team sees the filter's estimate, which predicts with the inputs taken
    ("dual", "curved", ["estimator.enabled=true", "noise.measurement_position_std=0.02",
                        "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04"]),
    ("dual", "turn", ["estimator.enabled=true", "noise.control_delay_steps=1", "faults.stop_robot=1",
                      "faults.stop_time_s=2.0", "noise.measurement_position_std=0.01"]),
    ("single", "curved", ["estimator.enabled=true", "safety.filter=false"]),
]


@pytest.mark.parametrize("strategy, path, overrides", CASES)
def test_the_compiled_loop_logs_what_python_steps(strategy: str, path: str, overrides: list[str]) -> None:
    scenario = _scenario(strategy, path, overrides)
    sim = Simulation(scenario, seed=20261224)
    compiled = sim.run()
    assert sim._plain is not None and sim.team.use_core  # the case ran in the compiled loop
    stepped, python = _stepped_in_python(scenario, seed=20261224)
    assert python.rng.bit_generator.state == sim.rng.bit_generator.state  # the same draws, no more
    assert _differences(compiled, stepped) == []
    assert compiled.qp_times_s.shape == stepped.qp_times_s.shape
    assert compiled.filter_times_s.shape == stepped.filter_times_s.shape


def test_the_cases_cover_filtered_steps_braking_and_modes() -> None:
    """The cases above exercise what the loop hands back to Python (else they would prove less)."""
    curved = Simulation(_scenario("dual", "curved")).run()
    assert np.any(curved.inputs != curved.nominal_inputs)  # the filter changed some inputs
    broken = Simulation(_scenario("dual", "turn", ["faults.break_tolerance_m=0.02"])).run()
    assert broken.outcome == "aborted"
    hybrid = Simulation(_scenario("hybrid", "composite")).run()
    assert hybrid.mode_switches > 0


def test_stepping_then_running_equals_one_run() -> None:
    scenario = _scenario("dual", "curved")
    whole = Simulation(scenario).run()
    sim = Simulation(scenario)
    states = [sim.step().states for _ in range(7)]
    np.testing.assert_array_equal(np.array(states), whole.states[1:8])
    assert _differences(sim.run(), whole) == []


def test_a_step_of_the_compiled_loop_is_timed() -> None:
    sim = Simulation(_scenario("dual", "curved"))
    start = time.perf_counter()
    log = sim.run()
    elapsed = time.perf_counter() - start
    assert np.all(log.sim_step_times_s > 0.0) and np.all(log.step_times_s > 0.0)
    assert log.sim_step_times_s.sum() <= sim.wall_time_s <= elapsed
    # a step's time holds its team step's: the robots' shares of it
    assert np.all(log.step_times_s.sum(axis=1) <= log.sim_step_times_s * (1 + 1e-9))
    assert log.qp_times_s.size == log.iterations.sum() and np.all(log.qp_times_s > 0.0)
    assert log.filter_times_s.size == log.steps and np.all(log.filter_times_s > 0.0)


def test_the_compiled_clock_is_perf_counter() -> None:
    buffer = clock_buffer()
    before = time.perf_counter()
    read = now_s(buffer)
    after = time.perf_counter()
    assert before <= read <= after


def _leaves(value):  # noqa: ANN001, ANN202
    if isinstance(value, tuple):
        for item in value:
            yield from _leaves(item)
    else:
        yield value


@pytest.mark.parametrize("overrides", [[], ["noise.measurement_position_std=0.01", "faults.stop_robot=1",
                                       "estimator.enabled=true"]])
def test_the_loops_tuples_hold_only_arrays_and_numbers(overrides: list[str]) -> None:
    # numba types a tuple of arrays and numbers in C at each call into the loop, and one holding any
    # other object (a generator) in Python: about 200 us a call instead of 16 (a hybrid run calls once a
    # step); the generator is handed over on its own
    sim = Simulation(_scenario("dual", "curved", overrides), seed=1)
    sim.step()
    (plain, noise, fault, estimator), buffers = sim._plain
    out = sim.recorder.next_plan()
    plan = (sim.team.core.arguments(buffers[0], buffers[1], out), (out.fallbacks, out.step_times_s))
    for part in (plan, sim._filter, plain, noise, fault, estimator, buffers):
        odd = [type(v).__name__ for v in _leaves(part)
               if not isinstance(v, np.ndarray | bool | int | float | np.bool_ | np.integer | np.floating)]
        assert odd == []


def test_a_simulation_that_overrides_measure_steps_in_python() -> None:
    # a subclass hooking measure() (to record the estimates, say) is called at every step
    class Counting(Simulation):
        calls = 0

        def measure(self) -> np.ndarray:
            Counting.calls += 1
            return super().measure()

    sim = Counting(_scenario("dual", "curved", ["estimator.enabled=true"]))
    log = sim.run()
    assert sim._plain is None
    assert Counting.calls == log.steps


def test_a_hybrid_run_steps_its_steady_stretches_in_the_loop() -> None:
    # a call per step only while the blend moves: the steady stretches run in one call each
    calls = []

    class Counting(Simulation):
        def _advance_compiled(self, limit: int) -> np.ndarray:
            calls.append(self.recorder.steps)
            return super()._advance_compiled(limit)

    log = Counting(_scenario("hybrid", "composite")).run()
    moving = int(np.count_nonzero(np.diff(log.blend) != 0.0))
    assert log.mode_switches > 0 and moving > 0
    assert moving < len(calls) <= moving + log.mode_switches + 4
    assert len(calls) < log.steps / 2


def test_a_measure_set_on_the_instance_is_called_at_every_step() -> None:
    sim = Simulation(_scenario("dual", "curved", ["estimator.enabled=true"]))
    calls = []
    measure = sim.measure

    def counted() -> np.ndarray:
        calls.append(sim.t)
        return measure()

    sim.measure = counted  # type: ignore[method-assign]
    log = sim.run()
    assert len(calls) == log.steps
