"""Sweeps: a run's outcome depends on its seed only, never on the engine or the number of workers.

Rows are compared as the exact CSV text ``sweep.csv`` holds, minus the
machine-dependent wall-time columns. The sweeps are small: one or two paths,
about a second of simulated time per run.
"""

from __future__ import annotations

import csv
import importlib.util
import inspect
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from scipy import stats

from formation_mpc.errors import InputError
from formation_mpc.experiments.intervals import t_interval, wilson_interval
from formation_mpc.experiments.sweep import execute, plan_sweep, run_seed, run_sweep, run_task
from formation_mpc.experiments.sweep_results import RUN_COLUMNS, WALL_TIME_COLUMNS, format_cell, summarize

DURATION_S = 1.0


def comparable(rows: list[dict]) -> list[dict[str, str]]:
    """Rows as their CSV text, without the wall-time columns."""
    return [{k: format_cell(v) for k, v in r.items() if k not in WALL_TIME_COLUMNS} for r in rows]


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def without_wall_time(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in WALL_TIME_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def tasks() -> list:
    return plan_sweep(["single", "dual"], ["straight", "turn"], runs=2, seed=7, duration_s=DURATION_S)


@pytest.fixture(scope="module")
def serial_rows(tasks: list) -> list[dict]:
    return execute(tasks, "local", workers=1)


# -- seeds ------------------------------------------------------------------------------------


def test_every_run_has_its_own_seed(tasks: list) -> None:
    seeds = [t.seed for t in tasks]
    assert len(set(seeds)) == len(seeds) == 8
    assert all(0 <= s < 2**63 for s in seeds)


def test_a_runs_seed_depends_on_its_own_identity_only() -> None:
    base = run_seed(7, "single", "turn", 1)
    assert run_seed(7, "single", "turn", 1) == base
    assert len({base, run_seed(8, "single", "turn", 1), run_seed(7, "dual", "turn", 1),
                run_seed(7, "single", "curved", 1), run_seed(7, "single", "turn", 2)}) == 5
    # adding runs, strategies or paths to the sweep leaves the seeds of the others alone
    small = plan_sweep(["single"], ["turn"], runs=2, seed=7, duration_s=DURATION_S)
    big = plan_sweep(["dual", "single"], ["straight", "turn"], runs=3, seed=7, duration_s=DURATION_S)
    seeds = {(t.strategy, t.path, t.replicate): t.seed for t in big}
    assert [t.seed for t in small] == [seeds["single", "turn", 0], seeds["single", "turn", 1]]


def test_the_seed_reaches_simulate_when_it_takes_one(tasks: list, monkeypatch: pytest.MonkeyPatch) -> None:
    import formation_mpc.api as api

    seen: list[dict] = []
    metrics = {"strategy": "x", "path": "y", "steps": 3}

    def with_seed(strategy=None, path="straight", settings=None, backend="dense", duration_s=None, seed=None):
        seen.append({"seed": seed})
        return SimpleNamespace(metrics=metrics)

    def without_seed(strategy=None, path="straight", settings=None, backend="dense", duration_s=None):
        seen.append({})
        return SimpleNamespace(metrics=metrics)

    monkeypatch.setattr(api, "simulate", with_seed)
    row = run_task(tasks[3])
    monkeypatch.setattr(api, "simulate", without_seed)
    run_task(tasks[3])
    assert seen == [{"seed": tasks[3].seed}, {}]
    # the row's own strategy and path win over the metrics'
    assert row == {"run": 3, "strategy": tasks[3].strategy, "path": tasks[3].path, "seed": tasks[3].seed,
                   "steps": 3}


# -- engines ----------------------------------------------------------------------------------


def test_serial_rows_are_in_run_order_with_the_metrics_columns(tasks: list, serial_rows: list[dict]) -> None:
    from formation_mpc.api import simulate

    assert [r["run"] for r in serial_rows] == list(range(len(tasks)))
    assert [(r["strategy"], r["path"]) for r in serial_rows[::2]] == [
        ("single", "straight"), ("single", "turn"), ("dual", "straight"), ("dual", "turn")
    ]
    seed = {"seed": tasks[0].seed} if "seed" in inspect.signature(simulate).parameters else {}
    direct = simulate(settings=tasks[0].settings, path="straight", duration_s=DURATION_S, **seed).metrics
    assert list(serial_rows[0])[:4] == list(RUN_COLUMNS)
    assert list(serial_rows[0])[4:] == [k for k in direct if k not in RUN_COLUMNS]
    # the row holds the metrics of the same run simulated directly
    assert comparable([{k: v for k, v in serial_rows[0].items() if k not in RUN_COLUMNS}]) == comparable(
        [{k: v for k, v in direct.items() if k not in RUN_COLUMNS}]
    )


def test_a_process_pool_gives_the_serial_rows(tasks: list, serial_rows: list[dict]) -> None:
    pooled = execute(tasks, "local", workers=2)
    assert comparable(pooled) == comparable(serial_rows)


def test_a_local_dask_cluster_gives_the_serial_rows(tasks: list, serial_rows: list[dict]) -> None:
    if importlib.util.find_spec("distributed") is None:
        pytest.skip('dask.distributed is not installed (pip install "formation-mpc[cluster]")')
    on_dask = execute(tasks, "dask", workers=2)
    assert comparable(on_dask) == comparable(serial_rows)


def test_engine_options_are_checked(tasks: list) -> None:
    with pytest.raises(InputError, match=r"^engine: expected local or dask, got 'spark'"):
        execute(tasks, "spark")
    with pytest.raises(InputError, match=r"^scheduler: needs the dask engine"):
        execute(tasks, "local", scheduler="tcp://127.0.0.1:1")
    with pytest.raises(InputError, match=r"^workers: expected a whole number of at least 1, got 0"):
        execute(tasks, "local", workers=0)


# -- files and resume -------------------------------------------------------------------------


def test_a_sweep_writes_sorted_rows_and_a_summary(
    tmp_path: Path, tasks: list, serial_rows: list[dict]
) -> None:
    result = run_sweep(tasks, tmp_path, "local", workers=2)
    rows = read_csv(tmp_path / "sweep.csv")
    assert without_wall_time(rows) == comparable(serial_rows)
    assert list(rows[0])[:4] == list(RUN_COLUMNS)
    assert result.resumed == 0
    summary = read_csv(tmp_path / "summary.csv")
    assert [(r["strategy"], r["path"], r["runs"]) for r in summary] == [
        ("single", "straight", "2"), ("single", "turn", "2"), ("dual", "straight", "2"), ("dual", "turn", "2")
    ]
    for cell in summary:
        members = [float(r["formation_deviation_max_m"]) for r in rows
                   if (r["strategy"], r["path"]) == (cell["strategy"], cell["path"])]
        assert float(cell["formation_deviation_max_m_mean"]) == pytest.approx(sum(members) / 2, rel=1e-12)
        assert cell["formation_deviation_max_m_n"] == "2"
    assert len(result.summary) == 4
    if importlib.util.find_spec("pyarrow") is not None:
        import pyarrow.parquet as pq

        table = pq.read_table(tmp_path / "sweep.parquet")
        assert table.column_names == list(rows[0])
        assert table.column("run").to_pylist() == list(range(len(tasks)))
        assert table.column("seed").to_pylist() == [t.seed for t in tasks]


class Interrupt(Exception):
    """Stands for Ctrl-C in the middle of a sweep."""


def test_an_interrupted_sweep_keeps_its_rows_and_resumes(
    tmp_path: Path, tasks: list, serial_rows: list[dict]
) -> None:
    def stop_after_three(done: int, total: int, row: dict) -> None:
        if done == 3:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_sweep(tasks, tmp_path, "local", workers=1, progress=stop_after_three)
    journal = tmp_path / "sweep.partial.csv"
    assert len(read_csv(journal)) == 3
    assert not (tmp_path / "sweep.csv").exists()
    with open(journal, "a", encoding="utf-8") as handle:
        handle.write("3,single,tu")  # a line cut short by the interruption
    simulated: list[int] = []
    result = run_sweep(tasks, tmp_path, "local", workers=1, resume=True,
                       progress=lambda done, total, row: simulated.append(row["run"]))
    assert simulated == [3, 4, 5, 6, 7]
    assert result.resumed == 3
    assert without_wall_time(read_csv(tmp_path / "sweep.csv")) == comparable(serial_rows)


def test_resume_refuses_another_sweep(tmp_path: Path, tasks: list) -> None:
    run_sweep(tasks[:2], tmp_path, "local", workers=1)
    other = plan_sweep(["single", "dual"], ["straight", "turn"], runs=2, seed=8, duration_s=DURATION_S)
    with pytest.raises(InputError, match=r"--resume: .* holds another sweep \(runs differ\)"):
        run_sweep(other[:2], tmp_path, "local", workers=1, resume=True)


def test_without_resume_a_sweep_starts_anew(tmp_path: Path, tasks: list) -> None:
    run_sweep(tasks[:2], tmp_path, "local", workers=1)
    simulated: list[int] = []
    run_sweep(tasks[:2], tmp_path, "local", workers=1,
              progress=lambda done, total, row: simulated.append(row["run"]))
    assert simulated == [0, 1]
    assert len(read_csv(tmp_path / "sweep.partial.csv")) == 2


# -- summary statistics -----------------------------------------------------------------------


def test_t_interval_against_the_t_table() -> None:
    interval = t_interval([1.0, 2.0, 3.0, 4.0])
    # t(0.975, 3 degrees of freedom) = 3.182446 from the table; s = sqrt(5/3)
    half = 3.182446305284263 * (5.0 / 3.0) ** 0.5 / 2.0
    assert interval.n == 4 and interval.estimate == 2.5
    assert interval.low == pytest.approx(2.5 - half, abs=1e-12)
    assert interval.high == pytest.approx(2.5 + half, abs=1e-12)
    assert t_interval([None, 3.0]) == type(interval)(1, 3.0, None, None)
    assert t_interval([]).estimate is None


@pytest.mark.parametrize(("successes", "n"), [(0, 3), (1, 3), (3, 3), (7, 20)])
def test_wilson_interval_against_scipy(successes: int, n: int) -> None:
    ours = wilson_interval(successes, n)
    reference = stats.binomtest(successes, n).proportion_ci(0.95, method="wilson")
    assert ours.estimate == successes / n
    assert ours.low == pytest.approx(reference.low, abs=1e-12)
    assert ours.high == pytest.approx(reference.high, abs=1e-12)


def test_summary_groups_by_strategy_and_path() -> None:
    rows = [
        {"strategy": "single", "path": "turn", "reached_goal": True, "time_to_goal_s": 10.0,
         "formation_deviation_mean_m": 0.01, "formation_deviation_max_m": 0.05},
        {"strategy": "single", "path": "turn", "reached_goal": False, "time_to_goal_s": None,
         "formation_deviation_mean_m": 0.03, "formation_deviation_max_m": 0.09},
        {"strategy": "dual", "path": "turn", "reached_goal": True, "time_to_goal_s": 9.0,
         "formation_deviation_mean_m": 0.02, "formation_deviation_max_m": 0.04},
    ]
    single, dual = summarize(rows)
    assert (single.strategy, single.runs, single.success.estimate) == ("single", 2, 0.5)
    assert single.metrics["time_to_goal_s"].n == 1  # only the run that reached the goal
    assert single.metrics["formation_deviation_mean_m"].estimate == pytest.approx(0.02)
    assert (dual.strategy, dual.runs, dual.success.estimate) == ("dual", 1, 1.0)


# -- the command line -------------------------------------------------------------------------


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "formation_mpc.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_sweep_command_writes_its_files_and_resumes_a_finished_sweep(tmp_path: Path) -> None:
    args = ("sweep", "--strategies", "single", "--paths", "straight,turn", "--runs", "2", "--seed", "3",
            "--duration", str(DURATION_S), "--workers", "2", "--out", "out")
    first = cli(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    out = tmp_path / "out"
    assert {"sweep.csv", "summary.csv", "sweep.partial.csv", "sweep.json"} <= {p.name for p in out.iterdir()}
    rows = read_csv(out / "sweep.csv")
    expected = plan_sweep(["single"], ["straight", "turn"], runs=2, seed=3, duration_s=DURATION_S)
    assert [(r["run"], r["strategy"], r["path"], r["seed"]) for r in rows] == [
        (str(t.run), t.strategy, t.path, str(t.seed)) for t in expected
    ]
    assert sum(line.startswith("sweep: ") for line in first.stderr.splitlines()) == 4
    assert "Wilson score interval" in first.stdout and "single    turn" in first.stdout
    again = cli(*args, "--resume", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "sweep: 4 of 4 runs taken from" in again.stderr
    assert read_csv(out / "sweep.csv") == rows


def test_ctrl_c_keeps_the_finished_runs_for_resume(tmp_path: Path) -> None:
    args = ["sweep", "--strategies", "single", "--paths", "turn", "--runs", "12", "--duration", "3",
            "--workers", "1", "--out", "out"]
    process = subprocess.Popen([sys.executable, "-m", "formation_mpc.cli", *args], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    journal = tmp_path / "out" / "sweep.partial.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        if journal.exists() and journal.read_text(encoding="utf-8").count("\n") >= 3:  # header and 2 runs
            break
        time.sleep(0.02)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "error: interrupted"
    assert "Traceback" not in stderr
    kept = read_csv(journal)
    assert 2 <= len(kept) < 12
    assert not (tmp_path / "out" / "sweep.csv").exists()
    resumed = cli(*args, "--resume", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"sweep: {len(kept)} of 12 runs taken from" in resumed.stderr
    rows = read_csv(tmp_path / "out" / "sweep.csv")
    assert [int(r["run"]) for r in rows] == list(range(12))
    by_run = {r["run"]: r for r in rows}
    assert all(by_run[r["run"]] == r for r in kept)  # the kept rows, wall times and all
