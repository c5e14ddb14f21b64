"""``sweep --world``: every run of the sweep clears the racks, and a path through one is refused up front."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from formation_mpc import simulate
from formation_mpc.errors import InputError
from formation_mpc.experiments.sweep import plan_fingerprint, plan_sweep, run_task

AISLE = (
    "[arena]\nx_min = -2.0\nx_max = 22.0\ny_min = -1.2\ny_max = 1.2\n"
    "[[racks]]\nname = \"rack A\"\nx_min = 6.0\nx_max = 14.0\ny_min = 0.62\ny_max = 1.2\n"
)
THROUGH = '[[racks]]\nname = "rack C"\nx_min = 8.0\nx_max = 9.0\ny_min = 0.3\ny_max = 2.0\n'


def test_each_run_of_a_sweep_carries_the_world_and_is_the_run_simulate_makes(tmp_path: Path) -> None:
    world = tmp_path / "aisle.toml"
    world.write_text(AISLE)
    tasks = plan_sweep(["dual"], ["straight"], 1, seed=5, duration_s=1.0, world=world)
    assert tasks[0].world is not None and tasks[0].world.names == ("rack A",)
    row = run_task(tasks[0])
    alone = simulate(strategy="dual", path="straight", seed=tasks[0].seed, duration_s=1.0, world=world)
    assert row["min_pair_distance_m"] == alone.metrics["min_pair_distance_m"]
    assert row["contact_steps"] == 0
    without = plan_sweep(["dual"], ["straight"], 1, seed=5, duration_s=1.0)
    assert "world" in plan_fingerprint(tasks) and "world" not in plan_fingerprint(without)


def test_a_path_through_a_rack_is_refused_before_any_run(tmp_path: Path) -> None:
    world = tmp_path / "w.toml"
    world.write_text(THROUGH)
    with pytest.raises(InputError, match="rack C"):
        plan_sweep(["single"], ["straight"], 1, world=world)
    with pytest.raises(InputError):
        plan_sweep(["single"], ["straight"], 1, world=tmp_path / "none.toml")


def test_cli_sweep_with_a_world(cli, tmp_path: Path) -> None:
    world = tmp_path / "aisle.toml"
    world.write_text(AISLE)
    out = tmp_path / "sweep"
    code, _stdout, err = cli(
        "sweep", "--strategies", "dual", "--paths", "straight", "--runs", "1", "--duration", "0.5",
        "--workers", "1", "--world", str(world), "--out", str(out),
    )
    assert code == 0, err
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 1 and rows[0]["contact_steps"] == "0"
    blocked = tmp_path / "w.toml"
    blocked.write_text(THROUGH)
    code, _stdout, err = cli(
        "sweep", "--strategies", "single", "--paths", "straight", "--runs", "1", "--workers", "1",
        "--world", str(blocked), "--out", str(tmp_path / "refused"),
    )
    assert code == 2
    assert err.startswith("error: ") and "rack C" in err and len(err.strip().splitlines()) == 1


def test_compare_with_seeded_runs_takes_the_world_into_every_run(cli, tmp_path: Path) -> None:
    world = tmp_path / "aisle.toml"
    world.write_text(AISLE)
    out = tmp_path / "cmp"
    code, _stdout, err = cli(
        "compare", "--strategies", "dual", "--paths", "straight", "--runs", "2", "--duration", "0.5",
        "--world", str(world), "--out", str(out),
    )
    assert code == 0, err
    assert f"Racks and arena read from `{world}`" in (out / "intervals.md").read_text()
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert len(rows) == 2 and all(r["contact_steps"] == "0" for r in rows)
    blocked = tmp_path / "w.toml"
    blocked.write_text(THROUGH)
    code, _stdout, err = cli(
        "compare", "--strategies", "single", "--paths", "straight", "--runs", "2",
        "--world", str(blocked), "--out", str(tmp_path / "refused"),
    )
    assert code == 2 and "rack C" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "refused" / "intervals.md").exists()
