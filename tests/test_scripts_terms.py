"""The authors' scripts' term options on the compiled builder and core against the readable oracle.

The readable builder (:func:`formation_mpc.control.fidelity_terms.readable_robot_terms`,
checked against the scripts' own lines in ``test_fidelity.py``) is the
definition; the compiled builder (:func:`formation_mpc.control.terms_kernel.fill_terms`)
must give the same rows at every step of real runs, each option on its own
and the ``paper-scripts`` presets whole, and the options the whole-team
compiled step takes must give the readable loop's run to 1e-9 at every step.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.fidelity_terms import core_supports_terms
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.reference import ReferenceBackend
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from test_robot_terms import run_both_builders

OPTIONS = [
    ("single", "turn", ["weights.heading=1000"]),
    ("dual", "curved", ["weights.terminal_stage=false"]),
    ("dual", "turn", ["formation.offset_yaw=reference"]),
    ("single", "curved", ["formation.relax_curvature=reference-yaw"]),
    ("dual", "turn", ["formation.heading_target=reference"]),
    ("dual", "straight", ["speed.reference_floor=1.0", "speed.end_zero_samples=5"]),
    ("dual", "curved", ["speed.leader_floor=2.5"]),
    ("single", "turn", ["strategy.speed_adjust=matching", "weights.matching=10"]),
    ("single", "curved", ["strategy.speed_adjust=none"]),
    ("dual", "turn", ["strategy.unlock_rule=scripts"]),
    ("single", "curved", ["strategy.unlock_rule=scripts", "strategy.unlock_shift_gain=4"]),
    ("dual", "curved", ["strategy.peer_prediction=previous"]),
    ("hybrid", "turn", ["weights.heading=500", "strategy.speed_adjust=matching",
                        "formation.deadband_m=0.05"]),
]
PRESETS = [("single", "curved"), ("single", "straight"), ("dual", "turn"), ("dual", "curved")]


@pytest.mark.parametrize("strategy, path, overrides", OPTIONS)
def test_compiled_terms_equal_the_readable_with_each_scripts_option(
    strategy: str, path: str, overrides: list[str]
) -> None:
    sim = Simulation(build_scenario(resolve_settings(strategy, None, overrides), path), duration_s=6.0)
    assert run_both_builders(sim) >= 4 * 100


@pytest.mark.parametrize("strategy, path", PRESETS)
def test_compiled_terms_equal_the_readable_on_the_paper_scripts_presets(strategy: str, path: str) -> None:
    settings = resolve_settings(strategy, None, ["goal.max_time_s=8"], preset="paper-scripts")
    assert run_both_builders(Simulation(build_scenario(settings, path))) >= 4 * 150


@pytest.mark.parametrize("strategy, path", [("single", "curved"), ("dual", "turn")])
def test_paper_scripts_run_with_compiled_terms_equals_the_readable_run(strategy: str, path: str) -> None:
    settings = resolve_settings(strategy, None, ["goal.max_time_s=8"], preset="paper-scripts")
    scenario = build_scenario(settings, path)
    n = scenario.formation.size
    fast_sim = Simulation(scenario, backends=[DenseBackend() for _ in range(n)])
    slow_sim = Simulation(scenario, backends=[ReferenceBackend() for _ in range(n)])
    fast, slow = fast_sim.run(), slow_sim.run()
    assert fast_sim.team.fast_terms and not slow_sim.team.fast_terms
    assert fast.outcome == slow.outcome and fast.steps == slow.steps
    np.testing.assert_allclose(fast.states, slow.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.inputs, slow.inputs, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.iterations, slow.iterations)


CORE_OPTIONS = [
    ("dual", "curved", ["weights.terminal_stage=false", "formation.offset_yaw=reference"]),
    ("single", "turn", ["formation.relax_curvature=reference-yaw", "formation.heading_target=reference"]),
    ("dual", "straight", ["speed.reference_floor=1.0", "speed.end_zero_samples=5",
                          "strategy.speed_adjust=none"]),
]


@pytest.mark.parametrize("strategy, path, overrides", CORE_OPTIONS)
def test_scripts_options_on_the_team_core_equal_the_readable_loop(
    strategy: str, path: str, overrides: list[str]
) -> None:
    settings = resolve_settings(strategy, None, ["safety.filter=false", *overrides])
    assert core_supports_terms(settings)
    scenario = build_scenario(settings, path)
    n = scenario.formation.size
    core_sim = Simulation(scenario, backends=[DenseBackend() for _ in range(n)], duration_s=8.0)
    oracle = Simulation(scenario, backends=[ReferenceBackend() for _ in range(n)], duration_s=8.0)
    core, readable = core_sim.run(), oracle.run()
    assert core_sim.team.core is not None and oracle.team.core is None
    assert core.outcome == readable.outcome and core.steps == readable.steps
    np.testing.assert_allclose(core.states, readable.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(core.inputs, readable.inputs, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(core.iterations, readable.iterations)


@pytest.mark.parametrize("override", [
    "weights.heading=1000", "strategy.speed_adjust=matching", "strategy.unlock_rule=scripts",
    "strategy.peer_prediction=previous", "speed.leader_floor=2.5",
])
def test_options_with_per_robot_links_plan_robot_by_robot(override: str) -> None:
    settings = resolve_settings("single", None, [override])
    assert not core_supports_terms(settings)
    sim = Simulation(build_scenario(settings, "straight"), duration_s=0.2)
    sim.run()
    assert sim.team.fast_terms and sim.team.core is None
