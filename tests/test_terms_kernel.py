"""The compiled term builder equals the readable one at every step of real runs."""

from __future__ import annotations

import pytest

from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from test_robot_terms import run_both_builders

CASES = [
    ("single", "turn", []),
    ("dual", "curved", []),
    ("hybrid", "turn", []),
    ("dual", "composite", ['formation.shape="grid:3x2:0.5"', "strategy.formation_frame=path"]),
    ("dual-full", "turn", ["strategy.lookahead_speed=measured"]),
    ("dual", "turn", ["formation.deadband_m=0.05"]),
]


@pytest.mark.parametrize("strategy, path, overrides", CASES)
def test_compiled_terms_equal_the_reference(strategy: str, path: str, overrides: list[str]) -> None:
    sim = Simulation(build_scenario(resolve_settings(strategy, None, overrides), path), duration_s=6.0)
    if not sim.team.fast_terms:
        pytest.skip("numba is not installed: the compiled builder is not in use")
    assert run_both_builders(sim) >= 4 * 100
