"""Findings judged from intervals: holds, does not hold, undecided."""

from __future__ import annotations

import numpy as np
from scipy import stats

from formation_mpc.experiments.findings import FAILS, HOLDS, UNDECIDED, judge, verdict, welch_interval
from formation_mpc.experiments.intervals import Interval


def test_welch_interval_matches_scipy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 0.3, 12), rng.normal(0.8, 0.1, 30)
    d = welch_interval(list(a), list(b))
    res = stats.ttest_ind(a, b, equal_var=False)
    ci = res.confidence_interval(0.95)
    assert np.isclose(d.estimate, a.mean() - b.mean())
    assert np.isclose(d.low, ci.low) and np.isclose(d.high, ci.high)


def test_verdicts():
    assert verdict(Interval(10, 0.5, 0.2, 0.8), 1e-4) == HOLDS
    assert verdict(Interval(10, -0.5, -0.8, -0.2), 1e-4) == FAILS
    assert verdict(Interval(10, 0.1, -0.2, 0.4), 1e-4) == UNDECIDED
    assert verdict(Interval(10, 0.0, 0.0, 0.0), 1e-4) == FAILS  # a tie does not make one smaller
    assert verdict(Interval(1, 0.5, None, None), 1e-4) == UNDECIDED


def _rows(strategy, path, times, dev_mean, dev_max):
    return [
        {"strategy": strategy, "path": path, "time_to_goal_s": t, "formation_deviation_mean_m": m,
         "formation_deviation_max_m": x}
        for t, m, x in zip(times, dev_mean, dev_max, strict=True)
    ]


def test_judge_from_runs():
    rng = np.random.default_rng(1)
    rows = []
    for path in ("straight", "turn", "curved"):
        rows += _rows("single", path, 10 + rng.normal(0, 0.1, 20), 0.05 + rng.normal(0, 0.001, 20),
                      0.20 + rng.normal(0, 0.05, 20))
        rows += _rows("dual", path, 12 + rng.normal(0, 0.1, 20), 0.05 + rng.normal(0, 0.001, 20),
                      0.10 + rng.normal(0, 0.01, 20))
    by = {(j.key, j.path): j for j in judge(rows)}
    assert len(by) == 9
    assert all(by[("a", p)].verdict == HOLDS for p in ("straight", "turn", "curved"))  # single faster
    assert by[("c", "straight")].verdict == HOLDS  # dual's max lower
    assert by[("d", "turn")].verdict == FAILS  # claim: dual's max higher; it is lower
    assert by[("b", "turn")].verdict == UNDECIDED  # the means are the same: no decision from 20 runs


def test_time_when_runs_missed_the_goal():
    rows = _rows("single", "turn", [None, None], [0.1, 0.1], [0.2, 0.2])
    rows += _rows("dual", "turn", [12.0, 12.1], [0.1, 0.1], [0.2, 0.2])
    by = {(j.key, j.path): j for j in judge(rows)}
    assert by[("a", "turn")].verdict == FAILS  # single never got there: not sooner
    straight = by[("a", "straight")]
    assert straight.verdict == UNDECIDED and "no single and dual runs" in straight.evidence


def test_compare_with_runs_writes_intervals(cli, tmp_path):
    code, out, err = cli(
        "compare", "--strategies", "single,dual", "--paths", "straight", "--runs", "2", "--seed", "1",
        "--noise-position", "0.005", "--duration", "3", "--out", str(tmp_path),
    )
    assert code == 0, err
    text = (tmp_path / "intervals.md").read_text()
    assert "2 seeded runs" in text and "(a) straight" in text
    assert "noise.measurement_position_std=0.005" in text
    assert (tmp_path / "runs.csv").read_text().count("\n") == 5  # header and 4 runs
    code, _, err = cli("compare", "--runs", "0", "--out", str(tmp_path))
    assert code == 2 and err.startswith("error: --runs")
    code, _, err = cli("compare", "--noise-position", "-1", "--out", str(tmp_path))
    assert code == 2 and err.startswith("error: --noise-position")


def test_reproduce_with_runs_judges_every_finding(cli, tmp_path):
    code, out, err = cli(
        "reproduce", "--runs", "2", "--duration", "2", "--no-plot", "--no-animate", "--out", str(tmp_path),
    )
    assert code == 0, err
    assert out.count(": undecided;") + out.count(": holds;") + out.count(": does not hold;") == 9
    assert (tmp_path / "report.md").exists() and (tmp_path / "intervals.md").exists()
