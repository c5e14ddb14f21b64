"""Stored results of the reference scenarios (tests/data/golden_paper_metrics.json) hold tightly.

Continuous metrics and final states to 1e-6 relative (1e-9 absolute near
zero), the number of steps (time to goal to the step) and every count exactly.
A change that moves results fails here; regenerate with
``PYTHONPATH=src python tests/update_golden.py`` only when the move is
intended, and show its printed diff in the commit (docs/testing.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from update_golden import CONTINUOUS, EXACT, RUNS, differences, golden_values

GOLDEN = json.loads((Path(__file__).parent / "data" / "golden_paper_metrics.json").read_text())
REL, ABS = GOLDEN["tolerances"]["rel"], GOLDEN["tolerances"]["abs"]


@pytest.mark.parametrize("key", RUNS)
def test_run_matches_golden(key: str) -> None:
    got = golden_values(key)
    want = GOLDEN["runs"][key]
    assert set(want) == set(got), "the stored run holds every value update_golden.py writes"
    assert got["outcome"] == "goal"
    for name in EXACT:
        assert got[name] == want[name], name
    for name in CONTINUOUS:
        assert got[name] == pytest.approx(want[name], rel=REL, abs=ABS), name
    np.testing.assert_allclose(got["final_states"], want["final_states"], rtol=REL, atol=ABS)


def test_differences_lists_each_moved_value() -> None:
    old = {"a/b": {"steps": 10, "control_effort": 2.0, "final_states": [[0.0, 1.0, 2.0, 3.0]]}}
    new = {"a/b": {"steps": 11, "control_effort": 2.0, "final_states": [[0.0, 1.5, 2.0, 3.0]]}}
    lines = differences(old, new)
    assert len(lines) == 2
    assert "steps" in lines[0] and "10" in lines[0] and "11" in lines[0] and "+1.00e-01 rel" in lines[0]
    assert "final_states[0].y" in lines[1] and "+5.00e-01 rel" in lines[1]
    assert differences(old, old) == []
