"""The defects found when the tool was attacked, one test (or a few) per defect and its class.

CLI cases run in this process (the ``cli`` fixture); runs are kept short.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import time
import types
import warnings
from pathlib import Path

import numpy as np
import pytest

from formation_mpc.errors import ConfigError, InputError
from formation_mpc.outputs.io import read_trajectory, trajectory_csv
from formation_mpc.settings.schema import (
    CommandLineOverrides,
    MpcSettings,
    Settings,
    paper_config,
    parse_set,
    resolve_settings,
    validate,
)
from formation_mpc.sim.run_budget import check_run_budget
from formation_mpc.world.scenarios import (
    PathWarning,
    checked_waypoints,
    load_waypoints_csv,
    path_labels,
)

SRC = str(Path(__file__).resolve().parents[1] / "src")


def write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert sum(line.startswith("error:") for line in lines) == 1, err
    assert "Traceback" not in err
    return lines[-1]


# -- 1. the final state in trajectory.csv and the MCAP ------------------------------------------------


def fake_log(steps: int = 3, n: int = 2, braking_from: int | None = None) -> types.SimpleNamespace:
    """A RunLog-like object with known values: state k of robot i is (k, i, 0.1 k, 0.5)."""
    rng = np.random.default_rng(0)
    states = np.array([[[k, i, 0.1 * k, 0.5] for i in range(n)] for k in range(steps + 1)], dtype=float)
    inputs = rng.normal(size=(steps, n, 2))
    references = rng.normal(size=(steps, n, 4))
    predictions = rng.normal(size=(steps, n, 4, 4))
    if braking_from is not None:  # what the loop logs while the team brakes: no plan
        references[braking_from:] = 0.0
        predictions[braking_from:] = 0.0
    return types.SimpleNamespace(
        t=np.arange(steps + 1) * 0.05, states=states, inputs=inputs, references=references,
        predictions=predictions, steps=steps,
    )


def test_the_trajectory_ends_with_the_final_state_and_no_input_or_reference() -> None:
    log = fake_log()
    rows = list(csv.DictReader(io.StringIO(trajectory_csv(log))))
    assert len(rows) == 2 * (log.steps + 1)
    last = rows[-2:]
    for i, row in enumerate(last):
        assert float(row["t"]) == pytest.approx(log.t[-1])
        assert [float(row[c]) for c in ("x", "y", "theta", "v")] == pytest.approx(list(log.states[-1, i]))
        assert [row[c] for c in ("a", "omega", "ref_x", "ref_y")] == ["", "", "", ""]
    # the rows before it are as they were: state, input applied from it, first reference
    assert float(rows[2]["a"]) == pytest.approx(log.inputs[1, 0, 0], abs=1e-6)
    assert float(rows[2]["ref_y"]) == pytest.approx(log.references[1, 0, 1], abs=1e-6)


def test_braking_steps_write_their_input_but_no_reference() -> None:
    log = fake_log(steps=4, braking_from=2)
    rows = list(csv.DictReader(io.StringIO(trajectory_csv(log))))
    for k in range(log.steps):
        for i in range(2):
            row = rows[2 * k + i]
            assert float(row["a"]) == pytest.approx(log.inputs[k, i, 0], abs=1e-6)  # the braking input
            assert (row["ref_x"] == "") == (k >= 2)  # never 0, 0


def test_read_trajectory_reads_empty_cells_as_nan(tmp_path: Path) -> None:
    path = write(tmp_path / "trajectory.csv", trajectory_csv(fake_log()))
    columns = read_trajectory(path)
    assert np.isnan(columns["a"][-1]) and np.isfinite(columns["a"][0])
    assert columns["x"][-1] == 3.0


def test_an_aborted_run_ends_at_rest_in_its_csv(tmp_path: Path) -> None:
    from formation_mpc.api import simulate

    result = simulate(
        strategy="single", path="straight", duration_s=6.0,
        overrides=["faults.stop_robot=3", "faults.stop_time_s=0.5"],
    )
    assert result.metrics["outcome"] == "aborted"
    result.save(tmp_path)
    rows = list(csv.DictReader((tmp_path / "trajectory.csv").open(encoding="utf-8")))
    final = rows[-4:]
    assert [float(r["t"]) for r in final] == pytest.approx([result.log.t[-1]] * 4)
    assert all(abs(float(r["v"])) < 1e-3 for r in final)  # at rest, not "a robot moving"
    braking = [r for r in rows[:-4] if r["ref_x"] == ""]
    assert braking, "the braking steps carry no reference"
    assert not any(r["ref_x"] == "0.000000" and r["ref_y"] == "0.000000" for r in rows)


def test_a_duration_shorter_than_one_step_is_refused(cli, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, _, err = cli("run", "--duration", "1e-9", "--out", str(out))
    assert code == 2
    assert "shorter than one control step" in error_line(err)
    assert not out.exists()


# -- 2. paths that share a file name ------------------------------------------------------------------


def test_two_paths_with_one_file_name_get_their_own_rows_and_folders(cli, tmp_path: Path) -> None:
    write(tmp_path / "a" / "route.csv", "x,y\n0,0\n3,0\n")
    write(tmp_path / "b" / "route.csv", "x,y\n0,0\n4,0\n")
    out = tmp_path / "s"
    paths = f"{tmp_path / 'a' / 'route.csv'},{tmp_path / 'b' / 'route.csv'}"
    code, _, err = cli("compare", "--strategies", "single", "--paths", paths, "--out", str(out),
                       "--duration", "0.2")
    assert code == 0, err
    rows = list(csv.DictReader((out / "summary.csv").open(encoding="utf-8")))
    assert len({r["path"] for r in rows}) == 2
    folders = [p for p in out.iterdir() if p.is_dir()]
    assert len(folders) == 2
    lengths = {json.loads((f / "metrics.json").read_text())["path"] for f in folders}
    assert lengths == {r["path"] for r in rows}


def test_a_comparison_into_an_old_one_leaves_none_of_its_runs(cli, tmp_path: Path) -> None:
    out = tmp_path / "c"
    code, _, err = cli("compare", "--strategies", "single", "--paths", "straight,turn", "--out", str(out),
                       "--duration", "0.1")
    assert code == 0, err
    write(out / "single_turn" / "notes.txt", "mine")
    code, _, err = cli("compare", "--strategies", "single", "--paths", "curved", "--out", str(out),
                       "--duration", "0.1")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["single_curved", "single_turn"]
    assert sorted(p.name for p in (out / "single_turn").iterdir()) == ["notes.txt"]


def test_path_labels() -> None:
    assert path_labels(["turn", "x/turn.csv", "y/route.csv"]) == ["turn", "x/turn.csv", "route"]
    with pytest.raises(InputError, match="same path, listed twice"):
        path_labels(["a/r.csv", "./a/r.csv"])


# -- 3, 4. sweeps: one per folder; SIGTERM and SIGKILL leave no worker --------------------------------


def test_a_second_sweep_into_a_busy_folder_is_refused(cli, tmp_path: Path) -> None:
    from formation_mpc.outputs.io import folder_lock

    out = tmp_path / "sweep"
    with folder_lock(out, "sweep"):
        code, _, err = cli("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1",
                           "--duration", "0.1", "--workers", "1", "--out", str(out))
    assert code == 2
    assert error_line(err).startswith(f"error: {out}: in use by another sweep")
    assert list(out.iterdir()) == []
    # once free, the same command runs
    code, _, err = cli("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1",
                       "--duration", "0.1", "--workers", "1", "--out", str(out))
    assert code == 0, err


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", encoding="utf-8") as handle:
            return handle.read().split(")")[-1].split()[0] not in ("Z", "X")  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killing_a_local_sweep_leaves_no_worker(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "sweep"
    proc = subprocess.Popen(
        [sys.executable, "-m", "formation_mpc.cli", "sweep", "--strategies", "single", "--paths", "straight",
         "--runs", "2000", "--workers", "2", "--set", "noise.measurement_position_std=0.01",
         "--out", str(out)],
        env={**os.environ, "PYTHONPATH": SRC}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.time() + 120
        workers: list[int] = []
        while time.time() < deadline and len(workers) < 2:
            time.sleep(0.2)
            workers = _children(proc.pid)
        assert len(workers) >= 2, "the pool did not start"
        time.sleep(1.0)  # the workers are inside their first runs
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        time.sleep(0.5)
        assert not [w for w in workers if _running(w)], "orphaned pool workers"
        if sig == signal.SIGTERM:
            assert proc.returncode == 143
            assert "run the same command with --resume" in err
            assert error_line(err) == "error: terminated"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# -- 5. --out ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", [["run"], ["sweep", "--strategies", "single", "--paths", "straight",
                                               "--runs", "1"], ["compare"]])
def test_an_empty_out_is_refused(cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "config.toml", "# mine\n")
    for form in (["--out", ""], ["--out="]):
        code, _, err = cli(*command, *form, "--duration", "0.1")
        assert code == 2
        assert error_line(err).startswith("error: --out: expected a name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.toml"]
    assert (tmp_path / "config.toml").read_text() == "# mine\n"


def test_a_run_into_an_old_run_folder_leaves_none_of_its_files(cli, tmp_path: Path) -> None:
    out = tmp_path / "run"
    for name in ("figure.png", "animation.gif", "run.mcap", "metrics.json"):
        write(out / name, "old")
    write(out / "notes.txt", "mine")
    code, _, err = cli("run", "--duration", "0.1", "--out", str(out))
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert names == ["config.toml", "log.npz", "metrics.json", "notes.txt", "trajectory.csv"]


# -- 6. sweep promises --------------------------------------------------------------------------------


def test_replicates_without_noise_warn(cli, tmp_path: Path) -> None:
    code, _, err = cli("sweep", "--strategies", "single", "--paths", "straight", "--runs", "2",
                       "--duration", "0.1", "--workers", "1", "--out", str(tmp_path / "s"))
    assert code == 0, err
    assert "warning: --runs 2: the single settings draw no noise" in err
    code, _, err = cli("sweep", "--strategies", "single", "--paths", "straight", "--runs", "2",
                       "--duration", "0.1", "--workers", "1", "--out", str(tmp_path / "t"),
                       "--set", "noise.actuation_std=0.1")
    assert code == 0, err
    assert "draw no noise" not in err


def test_a_missing_parquet_writer_warns(cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import formation_mpc.experiments.sweep as sweep

    monkeypatch.setattr(sweep, "write_parquet", lambda rows, columns, path: False)
    code, _, err = cli("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1",
                       "--duration", "0.1", "--workers", "1", "--out", str(tmp_path / "s"))
    assert code == 0, err
    assert "warning: sweep.parquet not written: it needs pyarrow" in err
    assert not (tmp_path / "s" / "sweep.parquet").exists()


# -- 7. the goal needs progress -----------------------------------------------------------------------


def test_a_closed_loop_is_not_at_its_goal_at_the_start() -> None:
    from formation_mpc.api import simulate

    loop = np.array([(0, 0), (5, 0), (8, 3), (5, 6), (0, 6), (-5, 3), (-3, 0), (0, 0)], dtype=float)
    result = simulate(path=loop, duration_s=1.0, overrides=[
        "formation.shape=\"grid:1x2:0.5\"", "noise.control_delay_steps=1",
    ])
    assert result.metrics["outcome"] == "timeout"  # one second into a 30 m loop: not at the goal
    assert result.log.steps == 20


# -- 8. paths the spline does not follow, or the formation cannot take ---------------------------------


def hairpin(radius: float) -> np.ndarray:
    phi = np.linspace(-np.pi / 2, np.pi / 2, 25)
    arc = [(5 + radius * np.cos(p), radius + radius * np.sin(p)) for p in phi]
    return np.array([(0, 0), (2.5, 0), *arc, (2.5, 2 * radius), (0, 2 * radius)])


def path_warnings(path) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checked_waypoints(paper_config("single"), path)
    return [str(w.message) for w in caught if issubclass(w.category, PathWarning)]


@pytest.mark.parametrize("name", ["straight", "turn", "curved", "composite"])
def test_the_built_in_paths_raise_no_path_warning(name: str) -> None:
    assert path_warnings(name) == []


def test_a_spline_that_swings_off_its_waypoints_warns() -> None:
    messages = path_warnings(np.array([(0, 0), (5, 0), (5.05, 0), (5.1, 0.02), (10, 0)]))
    assert len(messages) == 1 and "strays 0.4" in messages[0]


def test_a_tight_hairpin_warns_and_a_wide_one_does_not() -> None:
    assert any("turns by" in m for m in path_warnings(hairpin(1.0)))
    assert path_warnings(hairpin(4.0)) == []


def test_path_warnings_reach_the_command_line(cli, tmp_path: Path) -> None:
    path = write(tmp_path / "wiggle.csv", "x,y\n0,0\n5,0\n5.05,0\n5.1,0.02\n10,0\n")
    code, _, err = cli("run", "--path", str(path), "--duration", "0.1")
    assert code == 0
    assert any(line.startswith("warning: ") and "strays" in line for line in err.splitlines())


# -- 9. sizes bounded before memory is allocated ------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--formation", "grid:20000x20000:0.5"], r"400000000 robots, more than 2000"),
        (["--formation", "grid:99999999999x2:0.5"], r"expected grid:RxC:SPACING|square, grid"),
        (["--path", "/dev/zero"], r"/dev/zero: larger than"),
        (["--config", "/dev/zero"], r"/dev/zero: larger than"),
        (["--set", "goal.max_time_s=50000", "--set", "mpc.horizon=200"], r"would need about .* GB"),
    ],
)
def test_sizes_are_bounded_before_allocation(cli, args: list[str], pattern: str) -> None:
    import re

    code, _, err = cli("run", *args)
    assert code == 2
    assert re.search(pattern, error_line(err)), err


def test_the_run_budget_counts_steps_robots_and_horizon() -> None:
    s = paper_config("single")
    assert check_run_budget(s, 4) == 1200
    assert check_run_budget(s, 4, duration_s=2.0) == 40
    big = dataclasses.replace(s, mpc=dataclasses.replace(s.mpc, horizon=200),
                              goal=dataclasses.replace(s.goal, max_time_s=50_000.0))
    with pytest.raises(InputError, match="goal.max_time_s"):
        check_run_budget(big, 4)
    assert check_run_budget(big, 4, duration_s=10.0) == 200


# -- 10. numbers and formations -----------------------------------------------------------------------


@pytest.mark.parametrize("cell", ["5_0", "\u0665", "\uff11\uff10", "0x10"])
def test_waypoint_cells_are_plain_ascii_decimals(tmp_path: Path, cell: str) -> None:
    path = write(tmp_path / "p.csv", f"x,y\n0,0\n{cell},0\n20,0\n")
    with pytest.raises(InputError, match=r"p\.csv:3: x is not"):
        load_waypoints_csv(path)


@pytest.mark.parametrize("value", ["5_0", "0x10", "[1, 2_0, 3, 4]"])
def test_set_numbers_are_plain_decimals(value: str) -> None:
    with pytest.raises(ConfigError, match="plain decimal"):
        parse_set([f"weights.q={value}"])


def test_python_api_waypoints_must_be_numbers() -> None:
    from formation_mpc.api import simulate

    with pytest.raises(InputError, match="expected numbers"):
        simulate(path=[["0", "0"], ["5_0", "0"]], duration_s=0.1)


@pytest.mark.parametrize(
    "shape_and_set",
    [
        ([], ["formation.spacing=5e-324"]),
        ([], ["formation.spacing=0.06"]),
        (["grid:2x2:0.06"], []),
        (["FILE"], []),
    ],
)
def test_overlapping_bodies_are_refused_however_the_formation_is_given(tmp_path: Path, shape_and_set) -> None:
    shape, sets = shape_and_set
    file = write(tmp_path / "f.toml", "offsets = [[0.0, 0.0], [0.06, 0.0], [1.0, 1.0]]\n")
    if shape == ["FILE"]:
        shape = [str(file)]
    overrides = [*sets, *(f'formation.shape="{s}"' for s in shape)]
    settings = resolve_settings("single", None, overrides)
    with pytest.raises(InputError, match=r"apart .*less than two robot radii"):
        checked_waypoints(settings, "straight")


def test_settings_built_in_python_are_validated() -> None:
    from formation_mpc.api import simulate

    bad = dataclasses.replace(Settings(), mpc=MpcSettings(horizon=0))
    with pytest.raises(ConfigError, match=r"^mpc\.horizon: expected a value in \[1, 200\], got 0$"):
        simulate(settings=bad, duration_s=0.1)
    with pytest.raises(ConfigError, match=r"mpc\.dt: expected a number"):
        validate(dataclasses.replace(Settings(), mpc=MpcSettings(dt="0.05")))  # type: ignore[arg-type]


# -- 11. combinations -------------------------------------------------------------------------------


def test_a_sample_spacing_the_search_cannot_follow_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^path\.search_window: expected at least 250 samples at path\.ds"):
        resolve_settings(None, None, ["path.ds=0.001"])
    # the same spacing with a search window that follows v_max is accepted
    assert resolve_settings(None, None, ["path.ds=0.001", "path.search_window=250"]).path.ds == 0.001


def test_a_reference_that_cannot_reach_cruise_speed_warns() -> None:
    from formation_mpc.settings.schema import SettingsWarning

    def caught(overrides: list[str]) -> list[str]:
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            checked_waypoints(resolve_settings(None, None, overrides), "straight")
        return [str(w.message) for w in got if issubclass(w.category, SettingsWarning)]

    assert caught([]) == []
    assert "asks for 0.8 m/s, less than speed.cruise = 3" in caught(["strategy.lookahead_max_samples=2"])[0]


# -- 13. messages -------------------------------------------------------------------------------------


def test_a_csv_with_cr_line_endings_is_read(tmp_path: Path) -> None:
    path = write(tmp_path / "cr.csv", b"x,y\r0,0\r5,0\r\r10,0\r")
    assert load_waypoints_csv(path).tolist() == [[0, 0], [5, 0], [10, 0]]
    with pytest.raises(InputError, match=r"cr2\.csv:4: y is not a number"):
        load_waypoints_csv(write(tmp_path / "cr2.csv", b"x,y\r0,0\r5,0\r10,north\r"))


def test_an_empty_shape_is_named(cli) -> None:
    code, _, err = cli("run", "--set", 'formation.shape=""', "--duration", "0.1")
    assert code == 2
    assert error_line(err) == (
        "error: --set formation.shape: expected square, grid:RxC:SPACING or a TOML file, got ''"
    )


def test_a_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    config = write(tmp_path / "c.toml", b"\xef\xbb\xbf[mpc]\nhorizon = 7\n")
    assert resolve_settings(None, config).mpc.horizon == 7
    formation = write(tmp_path / "f.toml", b"\xef\xbb\xbfoffsets = [[0.0, 0.0], [0.0, 0.5]]\n")
    settings = resolve_settings(None, None, [f'formation.shape="{formation}"'])
    assert checked_waypoints(settings, "straight")[0] == "straight"


def test_path_and_option_typos_get_a_suggestion(cli) -> None:
    for args, hint in ((["run", "--path", "trun"], "did you mean 'turn'?"),
                       (["run", "--backend", "dnese"], "did you mean 'dense'?"),
                       (["compare", "--strategies", "singel"], "did you mean 'single'?"),
                       (["config", "--section", "gaol"], "did you mean 'goal'?")):
        code, _, err = cli(*args, "--duration", "0.1") if args[0] != "config" else cli(*args)
        assert code == 2
        assert error_line(err).endswith(f"({hint})"), err


def test_the_python_api_names_the_field_not_the_option() -> None:
    from formation_mpc.api import simulate

    for overrides, pattern in ((["mpc.horizon=0"], r"^mpc\.horizon: expected"),
                               (["mpc.horizon"], r"^overrides 'mpc\.horizon': expected section\.field=value"),
                               (["weights.q=5_0"], r"^weights\.q: expected plain decimal")):
        with pytest.raises(ConfigError, match=pattern) as err:
            simulate(overrides=overrides, duration_s=0.1)
        assert "--set" not in str(err.value)
    # the command line names its option
    with pytest.raises(ConfigError, match=r"^--set mpc\.horizon: expected"):
        resolve_settings(None, None, CommandLineOverrides(["mpc.horizon=0"]))


def test_experiment_api_errors_name_parameters_not_options() -> None:
    from formation_mpc.experiments.compare import run_grid
    from formation_mpc.experiments.sweep import engine, plan_sweep

    def enter_engine(**kwargs) -> None:
        with engine(**kwargs):
            pass

    calls = [
        lambda: plan_sweep(["single"], ["straight"], 0),
        lambda: plan_sweep(["single"], ["straight"], 1, seed=-1),
        lambda: plan_sweep(["single", "single"], ["straight"], 1),
        lambda: plan_sweep(["single", "dual"], ["straight", "turn"], 300_000),
        lambda: plan_sweep(["single"], ["a/r.csv", "./a/r.csv"], 1),
        lambda: run_grid(["single"], ["a/r.csv", "./a/r.csv"]),
        lambda: enter_engine(name="spark"),
        lambda: enter_engine(name="local", workers=0),
    ]
    for call in calls:
        with pytest.raises(InputError) as err:
            call()
        assert "--" not in str(err.value), str(err.value)


# -- 14. validated once, after the merge -------------------------------------------------------------


def test_a_file_value_made_consistent_by_an_override_is_accepted(tmp_path: Path) -> None:
    config = write(tmp_path / "c.toml", "[limits]\nv_max = 2.0\n")  # below speed.cruise = 3 on its own
    with pytest.raises(ConfigError, match=r"c\.toml: |speed\.cruise: expected at most limits\.v_max = 2\.0"):
        resolve_settings(None, config)
    s = resolve_settings(None, config, ["speed.cruise=1.5"])
    assert (s.limits.v_max, s.speed.cruise) == (2.0, 1.5)


def test_a_merged_error_names_the_source_of_its_field(tmp_path: Path) -> None:
    config = write(tmp_path / "c.toml", "[speed]\ncruise = 4.0\n")
    with pytest.raises(ConfigError, match=r"c\.toml: speed\.cruise: expected at most limits\.v_max = 3\.5"):
        resolve_settings(None, config, CommandLineOverrides(["limits.v_max=3.5"]))
