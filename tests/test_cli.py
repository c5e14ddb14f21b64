"""The command-line contract of DESIGN.md section 4, through a real subprocess."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from formation_mpc.settings.schema import paper_config, resolve_settings

METRICS_KEYS = {
    "strategy", "path", "backend", "outcome", "abort_reason", "reached_goal", "time_to_goal_s",
    "sim_time_s", "steps", "formation_deviation_mean_m", "formation_deviation_max_m",
    "tracking_error_mean_m", "tracking_error_max_m", "min_pair_distance_m", "solver_failures",
    "solve_time_median_us", "wall_time_s", "realtime_factor",
}
TRAJECTORY_HEADER = "t,robot,x,y,theta,v,a,omega,ref_x,ref_y"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``python -m formation_mpc.cli ARGS`` headless and capture its output."""
    return subprocess.run(
        [sys.executable, "-m", "formation_mpc.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


@pytest.fixture(scope="module")
def dual_turn_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess[str], Path]:
    out = tmp_path_factory.mktemp("run") / "dual_turn"
    result = cli("run", "--strategy", "dual", "--path", "turn", "--duration", "2", "--out", str(out),
                 cwd=out.parent)
    return result, out


def test_run_exits_zero(dual_turn_run) -> None:
    result, out = dual_turn_run
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["config.toml", "log.npz", "metrics.json", "trajectory.csv"]


def test_run_writes_the_trajectory(dual_turn_run) -> None:
    _, out = dual_turn_run
    lines = (out / "trajectory.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == TRAJECTORY_HEADER
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    rows = list(csv.DictReader(lines))
    assert len(rows) == 4 * (metrics["steps"] + 1)  # every state, the final one included
    assert [int(r["robot"]) for r in rows[:8]] == [0, 1, 2, 3, 0, 1, 2, 3]
    times = sorted({float(r["t"]) for r in rows})
    assert len(times) == metrics["steps"] + 1
    assert times[0] == 0.0
    assert times[1] == pytest.approx(0.05)
    assert times[-1] == pytest.approx(metrics["sim_time_s"])
    assert all(math.isfinite(float(value)) for r in rows[:-4] for value in r.values())
    # the final state: no input applied from it, no reference planned for it
    assert all(r[c] == "" for r in rows[-4:] for c in ("a", "omega", "ref_x", "ref_y"))


def test_run_writes_the_metrics(dual_turn_run) -> None:
    _, out = dual_turn_run
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    missing = METRICS_KEYS - set(metrics)
    assert not missing
    assert metrics["strategy"] == "dual"
    assert metrics["path"] == "turn"
    assert metrics["backend"] == "dense"
    assert metrics["outcome"] in {"goal", "timeout", "aborted"}
    assert metrics["reached_goal"] is (metrics["outcome"] == "goal")
    # 2 s cap at dt = 0.05 s: 40 steps unless the goal came first (it cannot on a 20 m path)
    assert metrics["steps"] == 40
    assert metrics["sim_time_s"] == pytest.approx(2.0)
    assert metrics["time_to_goal_s"] is None


def test_run_writes_a_config_that_round_trips(dual_turn_run) -> None:
    _, out = dual_turn_run
    seed = json.loads((out / "metrics.json").read_text(encoding="utf-8"))["seed"]
    paper = paper_config("dual")
    # the resolved config, with the seed the run drew
    expected = replace(paper, noise=replace(paper.noise, seed=seed))
    assert resolve_settings(None, out / "config.toml") == expected


def test_compare_writes_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    result = cli("compare", "--paths", "straight", "--duration", "1", "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    with open(out / "summary.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted(r["strategy"] for r in rows) == ["dual", "single"]
    assert {r["path"] for r in rows} == {"straight"}
    assert {"reached_goal", "time_to_goal_s", "formation_deviation_mean_m"} <= set(rows[0])
    for r in rows:
        assert int(r["steps"]) == 20
        run_dir = out / f"{r['strategy']}_straight"
        assert (run_dir / "metrics.json").is_file()
        assert (run_dir / "trajectory.csv").is_file()


def bad_header_csv(folder: Path) -> Path:
    path = folder / "bad_header.csv"
    path.write_text("a,b\n0,0\n5,0\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--set", "mpc.horizn=3"], ["mpc.horizn", "did you mean 'horizon'"]),
        (["--path", "{tmp}/missing.csv"], ["missing.csv", "no such"]),
        (["--path", "{bad_header}"], ["bad_header.csv:1", "header x,y"]),
        (["--duration", "-1"], ["--duration"]),
        (["--backend", "nope"], ["--backend", "nope"]),
        (["--strategy", "nope"], ["strategy", "nope"]),
    ],
    ids=["unknown-set-key", "missing-csv", "bad-csv-header", "negative-duration", "bad-backend",
         "bad-strategy"],
)
def test_bad_input_exits_2_with_one_error_line(tmp_path: Path, args: list[str], words: list[str]) -> None:
    bad_header = bad_header_csv(tmp_path)
    out = tmp_path / "out"
    args = [a.format(tmp=tmp_path, bad_header=bad_header) for a in args]
    result = cli("run", *args, "--out", str(out), cwd=tmp_path)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for word in words:
        assert word in lines[0]
    assert not (out / "metrics.json").exists()
    assert not out.exists() or not any(out.iterdir())


def test_compare_bad_strategy_list(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    result = cli("compare", "--strategies", "single,nope", "--paths", "straight", "--out", str(out),
                 cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith("error: --strategies")
    assert "Traceback" not in result.stderr
    assert not (out / "summary.csv").exists()
