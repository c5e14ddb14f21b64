"""The stepping API: reset/step/done/run, a user's controller on one robot, the input-filter hook."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.protocol import Controller, Observation
from formation_mpc.errors import InputError
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation, TeamState
from formation_mpc.world.scenarios import build_scenario


def _scenario(strategy: str = "dual", path: str = "straight", overrides: list[str] | None = None):
    return build_scenario(resolve_settings(strategy, None, overrides or []), path)


def test_stepping_to_the_end_equals_run() -> None:
    scenario = _scenario(overrides=["noise.measurement_position_std=0.01"])
    whole = Simulation(scenario, duration_s=3.0, seed=5).run()
    sim = Simulation(scenario, duration_s=3.0, seed=5)
    first = sim.reset(seed=5)
    assert isinstance(first, TeamState) and first.t == 0.0 and not first.done
    np.testing.assert_array_equal(first.states, whole.states[0])
    states = []
    while not sim.done:
        state = sim.step()
        states.append(state.states)
    assert state.done and state.outcome == whole.outcome == "timeout"
    assert state.t == pytest.approx(3.0)
    np.testing.assert_array_equal(np.array(states), whole.states[1:])
    np.testing.assert_array_equal(sim.log().inputs, whole.inputs)
    with pytest.raises(RuntimeError):
        sim.step()
    # reset starts over: the same seed gives the same run again
    sim.reset(seed=5)
    np.testing.assert_array_equal(sim.run().states, whole.states)


def test_a_reset_repeats_a_run_whose_qps_start_from_the_last_working_set_bit_for_bit() -> None:
    """From 20 variables each QP starts from the working set of the one before in the same buffers; a reset
    starts the backends it reuses cold, so the run is the same as the first and as a fresh simulation's."""
    from formation_mpc.qp.dense import DenseBackend

    scenario = _scenario(overrides=["mpc.horizon=20", "noise.measurement_position_std=0.01"])
    backends = [DenseBackend() for _ in range(scenario.formation.size)]
    sim = Simulation(scenario, duration_s=1.0, seed=3, backends=backends)
    first = sim.run()
    sim.reset(seed=3)
    np.testing.assert_array_equal(sim.run().inputs, first.inputs)
    np.testing.assert_array_equal(Simulation(scenario, duration_s=1.0, seed=3).run().inputs, first.inputs)


class Crawl:
    """A user controller: accelerate to 0.3 m/s, steer toward heading 0."""

    def __init__(self) -> None:
        self.seen: list[Observation] = []

    def act(self, observation: Observation) -> np.ndarray:
        self.seen.append(observation)
        x, _, theta, v = observation.state
        return np.array([2.0 * (0.3 - v), -1.0 * theta])


def test_user_controller_drives_one_robot_and_the_others_follow_its_shared_prediction() -> None:
    scenario = _scenario("single")
    crawl = Crawl()
    assert isinstance(crawl, Controller)
    sim = Simulation(scenario, duration_s=4.0, controllers={0: crawl})
    log = sim.run()
    dt = scenario.settings.mpc.dt
    lim = scenario.settings.limits
    assert len(crawl.seen) == log.steps == 80
    assert [o.t for o in crawl.seen[:3]] == pytest.approx([0.0, dt, 2 * dt])
    assert all(o.robot == 0 and o.dt == dt for o in crawl.seen)
    # the input applied is the controller's, clipped to the actuator limits
    o = crawl.seen[10]
    bound = np.array([lim.a_max, lim.omega_max])
    want = np.clip([2.0 * (0.3 - o.state[3]), -o.state[2]], -bound, bound)
    np.testing.assert_allclose(log.inputs[10, 0], want, atol=1e-12)
    np.testing.assert_array_equal(o.team_states[0], o.state)
    np.testing.assert_array_equal(o.previous_input, log.inputs[9, 0])
    # robot 0 creeps at 0.3 m/s, far below the path's speed profile; the single-leader
    # followers slow to its pace (they read its shared prediction) and keep steady gaps
    assert log.states[-1, 0, 3] == pytest.approx(0.3, abs=0.02)
    assert np.max(scenario.tracks[1].speed) > 0.9
    np.testing.assert_allclose(log.states[-20:, 1:, 3], 0.3, atol=0.05)
    assert not log.fallbacks.any()
    offsets = scenario.formation.offsets
    for i in (1, 2, 3):
        gaps = np.hypot(*(log.states[-20:, i, :2] - log.states[-20:, 0, :2]).T)
        assert np.ptp(gaps) < 0.01
        assert gaps[-1] == pytest.approx(np.hypot(*(offsets[i] - offsets[0])), abs=0.2)


def test_a_controller_without_act_or_on_a_missing_robot_is_refused() -> None:
    with pytest.raises(InputError, match="controllers"):
        Simulation(_scenario(), controllers={7: Crawl()})
    with pytest.raises(InputError, match="act"):
        Simulation(_scenario(), controllers={1: object()})


def test_input_filter_sees_the_commands_and_its_output_is_what_moves_the_plant() -> None:
    calls = []

    def halve(t: float, measured: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        calls.append((t, measured.shape, inputs.copy()))
        return 0.5 * inputs

    scenario = _scenario("dual")
    log = Simulation(scenario, duration_s=1.0, input_filter=halve).run()
    assert len(calls) == log.steps == 20
    for k, (t, shape, commanded) in enumerate(calls):
        assert t == pytest.approx(k * scenario.settings.mpc.dt)
        assert shape == (4, 4)
        np.testing.assert_allclose(log.inputs[k], 0.5 * commanded, atol=0)


class Broken:
    def act(self, observation: Observation) -> np.ndarray:
        return np.array([np.nan, 0.0])


def test_a_controller_returning_no_finite_input_is_an_input_error_naming_the_robot() -> None:
    sim = Simulation(_scenario("single"), duration_s=1.0, controllers={2: Broken()})
    with pytest.raises(InputError, match="robot 2"):
        sim.step()
