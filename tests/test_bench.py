"""Smoke test of ``formation-mpc bench --quick``: the JSON has the documented keys and sane values.

No speed is asserted here (speed lives in the benchmark itself); only that the
measurements exist, are positive, ordered, and consistent with each other.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

STATS_KEYS = {"median_us", "p90_us", "p99_us", "max_us", "count"}
SCENARIO_KEYS = {
    "strategy", "path", "outcome", "steps", "sim_time_s", "wall_time_s", "realtime_factor",
    "qp_us", "robot_step_us", "sim_step_us", "iterations_mean", "iterations_max", "realtime",
    "reference_path", "dense_vs_cvxpy",
}
SCALING_KEYS = {
    "steps", "sim_time_s", "wall_time_s", "realtime_factor", "qp_us", "robot_step_us", "sim_step_us",
    "iterations_mean",
}


def _bench(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "formation_mpc.cli", "bench", *args],
        cwd=cwd, capture_output=True, text=True, timeout=600, check=False,
    )


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, str]:
    folder = tmp_path_factory.mktemp("bench")
    done = _bench(["--quick", "--json", str(folder / "bench.json")], folder)
    assert done.returncode == 0, done.stderr
    return json.loads((folder / "bench.json").read_text(encoding="utf-8")), done.stdout


def _check_stats(stats: dict) -> None:
    assert set(stats) == STATS_KEYS
    assert stats["count"] > 0
    assert 0 < stats["median_us"] <= stats["p90_us"] <= stats["p99_us"] <= stats["max_us"]


def test_report_has_the_documented_sections(quick_report: tuple[dict, str]) -> None:
    data, _ = quick_report
    assert set(data) == {
        "machine", "options", "scenarios", "horizon_scaling", "path_length_scaling", "path_length_cost_ratio",
        "robots_scaling", "targets", "run_kinds",
    }
    assert data["options"]["quick"] is True
    assert data["machine"]["nproc"] >= 1 and data["machine"]["python"]
    pairs = {(s["strategy"], s["path"]) for s in data["scenarios"]}
    assert pairs == {(a, b) for a in ("single", "dual") for b in ("straight", "turn", "curved")}


def test_scenario_times_are_positive_ordered_and_consistent(quick_report: tuple[dict, str]) -> None:
    data, _ = quick_report
    for s in data["scenarios"]:
        assert SCENARIO_KEYS <= set(s)
        for key in ("qp_us", "robot_step_us", "sim_step_us"):
            _check_stats(s[key])
        assert s["outcome"] == "goal"
        assert s["sim_time_s"] == pytest.approx(s["steps"] * 0.05)
        assert s["realtime_factor"] == pytest.approx(s["sim_time_s"] / s["wall_time_s"], rel=1e-9)
        # a robot step holds at least one QP; a simulation step holds every robot's step
        assert s["robot_step_us"]["median_us"] >= s["qp_us"]["median_us"]
        assert s["sim_step_us"]["median_us"] >= s["robot_step_us"]["median_us"]
        assert 1.0 <= s["iterations_mean"] <= s["iterations_max"] <= 5
        rt = s["realtime"]
        assert rt["budget_ms"] == pytest.approx(50.0)
        _check_stats(rt["worst_robot_step_us"])
        assert rt["margin_min"] == pytest.approx(rt["budget_ms"] * 1e3 / rt["worst_robot_step_us"]["max_us"])
        assert 0 <= rt["steps_over_budget"] <= s["steps"]


def test_side_by_side_comparisons_agree_in_results(quick_report: tuple[dict, str]) -> None:
    data, _ = quick_report
    with_reference = [s for s in data["scenarios"] if s["reference_path"] is not None]
    assert with_reference, "quick mode keeps the reference path on one scenario"
    for s in with_reference:
        ref = s["reference_path"]
        assert ref["max_input_diff"] is not None and ref["max_input_diff"] <= 1e-9
        assert ref["speedup_robot_step"] == pytest.approx(
            ref["robot_step_us"]["median_us"] / s["robot_step_us"]["median_us"]
        )
    for s in data["scenarios"]:
        oracle = s["dense_vs_cvxpy"]
        if oracle is None:  # cvxpy not installed
            continue
        assert oracle["samples"] > 0
        _check_stats(oracle["dense_us"])
        _check_stats(oracle["cvxpy_us"])
        _check_stats(oracle["dense_back_to_back_us"])
        assert oracle["speed_ratio"] == pytest.approx(
            oracle["cvxpy_us"]["median_us"] / oracle["dense_us"]["median_us"]
        )
        assert oracle["max_input_diff"] <= 1e-5


def test_scaling_tables(quick_report: tuple[dict, str]) -> None:
    data, _ = quick_report
    horizons = [p["horizon"] for p in data["horizon_scaling"]]
    assert horizons[0] == 5 and len(horizons) >= 2
    lengths = [p["length_m"] for p in data["path_length_scaling"]]
    assert lengths == [20.0, 2000.0]
    assert [p["robots"] for p in data["robots_scaling"]] == [4, 8]
    for point in data["horizon_scaling"] + data["path_length_scaling"] + data["robots_scaling"]:
        assert SCALING_KEYS <= set(point)
        _check_stats(point["sim_step_us"])
        assert point["realtime_factor"] == pytest.approx(point["sim_time_s"] / point["wall_time_s"], rel=1e-9)
    long, short = data["path_length_scaling"][1], data["path_length_scaling"][0]
    assert long["samples"] > 50 * short["samples"]
    assert data["path_length_cost_ratio"] == pytest.approx(
        long["sim_step_us"]["median_us"] / short["sim_step_us"]["median_us"]
    )


def test_terminal_table_names_every_scenario(quick_report: tuple[dict, str]) -> None:
    _, stdout = quick_report
    for name in ("single straight", "dual curved", "horizon scaling", "path length scaling", "team size"):
        assert name in stdout


def test_json_into_a_missing_folder_is_an_input_error(tmp_path: Path) -> None:
    done = _bench(["--quick", "--json", str(tmp_path / "missing" / "bench.json")], tmp_path)
    assert done.returncode == 2
    assert done.stderr.startswith("error: --json")
    assert "Traceback" not in done.stderr


def test_targets_table_states_each_target_with_its_figure(quick_report: tuple[dict, str]) -> None:
    data, text = quick_report
    targets = data["targets"]["targets"]
    names = {t["name"] for t in targets}
    assert {"dual curved through simulate()", "per-robot control step (paper scenarios)",
            "horizon 10, dual curved", "sweep of the paper grid"} <= names
    for t in targets:
        assert t["measured"] > 0
        reached = t["measured"] >= t["goal"] if t["higher_is_better"] else t["measured"] <= t["goal"]
        assert t["met"] == reached
        assert t["name"] in text
    qp = data["targets"]["qp"]
    assert 0 < qp["daqp_c_floor_us"] < qp["qp_us"]
    assert qp["distance_to_floor"] > 1.0


def test_run_kinds_name_the_code_each_kind_runs_on(quick_report: tuple[dict, str]) -> None:
    data, text = quick_report
    kinds = {r["kind"]: r for r in data["run_kinds"]}
    assert list(kinds)[0] == "plain"
    for r in kinds.values():
        assert r["steps"] > 0 and r["cpu_s"] > 0 and r["realtime_factor"] > 0
        assert r["kind"] in text
    compiled = {"plain", "measurement noise 1 cm", "[estimator] on, 2 cm noise", "control delay 2 steps",
                "hybrid strategy"}
    assert {k for k, r in kinds.items() if r["code"] == "compiled loop"} == compiled
    assert kinds["a user controller on robot 2"]["code"] == "Python steps, compiled team step"
    assert kinds["stepping API: step() to the end"]["code"] == "compiled loop, a call per step"
    assert kinds["a user controller on robot 2"]["outcome"] == "goal"
