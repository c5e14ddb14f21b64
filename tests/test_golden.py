"""The six paper scenarios keep their stored metrics (tests/data/golden_paper_metrics.json).

A change that moves results fails here; regenerate with tests/update_golden.py only
when the move is intended.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation_mpc import simulate

GOLDEN = json.loads((Path(__file__).parent / "data" / "golden_paper_metrics.json").read_text())


@pytest.mark.parametrize("key", sorted(GOLDEN["runs"]))
def test_paper_scenario_matches_golden(key: str) -> None:
    strategy, path = key.split("/")
    metrics = simulate(strategy=strategy, path=path).metrics
    expected = GOLDEN["runs"][key]
    assert metrics["outcome"] == expected["outcome"]
    assert metrics["solver_failures"] == expected["solver_failures"]
    for name, tol in GOLDEN["tolerances"].items():
        want = expected[name]
        if want is None:
            assert metrics[name] is None, name
            continue
        assert metrics[name] == pytest.approx(want, rel=tol.get("rel", 0.0), abs=tol.get("abs", 0.0)), name


def test_all_paper_scenarios_reach_the_goal() -> None:
    assert all(run["outcome"] == "goal" for run in GOLDEN["runs"].values())
