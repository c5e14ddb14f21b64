"""The sweep journal: every line readable at once, synced to disk within a second, not once per run."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation_mpc.experiments import sweep_results
from formation_mpc.experiments.sweep_results import Journal


def row(run: int) -> dict:
    return {"run": run, "strategy": "dual", "path": "curved", "seed": 7, "time_to_goal_s": 9.95}


def test_lines_are_readable_at_once_and_synced_at_most_once_a_second(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    syncs = []
    clock = [100.0]
    monkeypatch.setattr(sweep_results.os, "fsync", lambda fd: syncs.append(fd))
    monkeypatch.setattr(sweep_results.time, "monotonic", lambda: clock[0])
    journal = Journal(tmp_path / "sweep.partial.csv", resume=False)
    for run in range(20):
        journal.append(row(run))
        clock[0] += 0.01
        lines = (tmp_path / "sweep.partial.csv").read_text().splitlines()
        assert len(lines) == run + 2  # the header and every run so far, before any sync
    assert syncs == []
    clock[0] += sweep_results.SYNC_INTERVAL_S
    journal.append(row(20))
    assert len(syncs) == 1
    journal.sync()
    assert len(syncs) == 1  # nothing written since
    journal.append(row(21))
    journal.sync()
    assert len(syncs) == 2
    again = Journal(tmp_path / "sweep.partial.csv", resume=True)
    assert sorted(again.rows) == list(range(22))
