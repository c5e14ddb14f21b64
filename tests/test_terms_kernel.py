"""The compiled term builder equals the readable one at every step of real runs."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario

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
    team = sim.team
    team.use_core = False  # robot by robot, so each robot's compiled terms can be checked
    if not team.fast_terms:
        pytest.skip("numba is not installed: the compiled builder is not in use")
    checked = 0
    original = team._robot_terms_compiled

    def both(i: int):
        start = int(team.nearest[i])
        fast_terms, fast_ref, fast_idx = original(i)
        fast_nearest = int(team.nearest[i])
        team.nearest[i] = start
        ref_terms, ref_ref, ref_idx = team.robot_terms_reference(i)
        nonlocal checked
        checked += 1
        assert fast_nearest == int(team.nearest[i])
        np.testing.assert_array_equal(fast_idx, ref_idx)
        np.testing.assert_allclose(fast_ref, ref_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast_terms.rows, ref_terms.rows, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast_terms.targets, ref_terms.targets, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(fast_terms.weights, ref_terms.weights)
        if ref_terms.deadband is None:
            assert fast_terms.deadband is None
        else:
            np.testing.assert_array_equal(fast_terms.deadband, ref_terms.deadband)
        return fast_terms, fast_ref, fast_idx

    team._robot_terms_compiled = both
    sim.run()
    assert checked >= 4 * 100
