"""Saved runs are complete and reproducible: log.npz, RunResult.load, plot/animate/export RUN_DIR, seeds."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_mpc import RunResult, simulate
from formation_mpc.errors import InputError

NOISE = ["noise.measurement_position_std=0.02", "noise.actuation_std=0.05", "noise.initial_heading_std=0.02"]


def assert_same_log(a, b, skip_timing: bool = False) -> None:
    """Every field of two RunLogs equal, arrays bit for bit (wall-clock timings skipped if asked)."""
    timing = {"step_times_s", "qp_times_s", "wall_time_s", "sim_step_times_s"}
    for f in dataclasses.fields(a):
        if skip_timing and f.name in timing:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and x.shape == y.shape, f.name
            assert x.dtype == y.dtype, (f.name, x.dtype, y.dtype)
            assert np.array_equal(x, y), f.name
        else:
            assert x == y and type(x) is type(y), (f.name, x, y)


@pytest.fixture(scope="module")
def hybrid_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("saved") / "hybrid"
    result = simulate(strategy="hybrid", path="turn", duration_s=1.5, overrides=NOISE)
    result.save(out)
    return result, out


def test_load_gives_back_the_run_bit_for_bit(hybrid_run):
    result, out = hybrid_run
    loaded = RunResult.load(out)
    assert_same_log(result.log, loaded.log)
    assert loaded.metrics == json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert loaded.scenario.settings == result.scenario.settings
    assert loaded.scenario.strategy == result.scenario.strategy
    assert loaded.scenario.name == result.scenario.name
    for a, b in zip(loaded.scenario.tracks, result.scenario.tracks, strict=True):
        assert np.array_equal(a.path.x, b.path.x) and np.array_equal(a.speed_cap, b.speed_cap)
    assert np.array_equal(loaded.scenario.formation.offsets, result.scenario.formation.offsets)
    assert loaded.scenario.formation.side_pairs == result.scenario.formation.side_pairs
    assert loaded.backend == result.backend
    # the final state is in the record, not only in trajectory.csv's last step
    assert loaded.log.states.shape[0] == loaded.log.steps + 1


def test_seed_recorded_and_repeats_the_noisy_run(hybrid_run):
    result, out = hybrid_run
    seed = result.metrics["seed"]
    assert isinstance(seed, int) and 0 <= seed < 2**63
    assert f"seed = {seed}" in (out / "config.toml").read_text(encoding="utf-8")
    again = simulate(strategy="hybrid", path="turn", duration_s=1.5, overrides=NOISE, seed=seed)
    assert_same_log(result.log, again.log, skip_timing=True)
    # the saved config alone repeats it too: it carries the seed
    from_config = simulate(path="turn", duration_s=1.5, config_file=out / "config.toml")
    assert from_config.metrics["seed"] == seed
    assert_same_log(result.log, from_config.log, skip_timing=True)


def test_unseeded_runs_draw_different_seeds_and_noise():
    a = simulate(strategy="single", path="straight", duration_s=0.3, overrides=NOISE)
    b = simulate(strategy="single", path="straight", duration_s=0.3, overrides=NOISE)
    assert a.metrics["seed"] != b.metrics["seed"]
    assert not np.array_equal(a.log.states, b.log.states)


def test_bad_seed_is_an_input_error():
    for bad in (-1, 2**63, 1.5, True):
        with pytest.raises(InputError, match="seed"):
            simulate(strategy="single", duration_s=0.1, seed=bad)
    with pytest.raises(InputError, match="noise.seed"):
        simulate(strategy="single", duration_s=0.1, overrides=["noise.seed=-2"])


def test_load_errors_name_the_missing_file(tmp_path, hybrid_run):
    with pytest.raises(InputError, match="no such run folder"):
        RunResult.load(tmp_path / "absent")
    _, out = hybrid_run
    partial = tmp_path / "partial"
    partial.mkdir()
    for name in ("metrics.json", "config.toml"):
        (partial / name).write_bytes((out / name).read_bytes())
    with pytest.raises(InputError, match=r"log\.npz: missing"):
        RunResult.load(partial)
    (partial / "log.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"log\.npz: cannot read"):
        RunResult.load(partial)


def test_repr_is_one_short_line(hybrid_run):
    result, _ = hybrid_run
    text = repr(result)
    assert "\n" not in text and len(text) < 300
    assert text.startswith("RunResult(strategy='hybrid', path='turn', robots=4,")
    assert f"seed={result.metrics['seed']}" in text


def test_to_pandas_long_format(hybrid_run):
    pd = pytest.importorskip("pandas")
    result, _ = hybrid_run
    frame = result.to_pandas()
    assert isinstance(frame, pd.DataFrame)
    log = result.log
    n = log.states.shape[1]
    assert len(frame) == n * (log.steps + 1)
    row = frame[(frame.robot == 2) & np.isclose(frame.t, log.t[7])].iloc[0]
    assert (row.x, row.y, row.theta, row.v) == tuple(log.states[7, 2])
    assert (row.a, row.omega) == tuple(log.inputs[7, 2])
    assert (row.ref_x, row.ref_y, row.ref_v) == tuple(log.references[7, 2, [0, 1, 3]])
    last = frame[frame.t == log.t[-1]]
    assert last.a.isna().all() and np.array_equal(last.x.to_numpy(), log.states[-1, :, 0])


def test_to_pandas_without_pandas(monkeypatch, hybrid_run):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        hybrid_run[0].to_pandas()


def test_plot_of_a_saved_run_is_the_run_plot_figure(cli, tmp_path):
    out = tmp_path / "D"
    code, _, err = cli("run", "--strategy", "dual", "--path", "turn", "--duration", "2", "--plot",
                       "--out", str(out))
    assert code == 0, err
    first = (out / "figure.png").read_bytes()
    (out / "figure.png").unlink()
    code, _, err = cli("plot", str(out))
    assert code == 0, err
    assert (out / "figure.png").read_bytes() == first
    # and RunResult.plot draws that figure too
    from PIL import Image

    RunResult.load(out).plot(tmp_path / "api.png")
    api, run = (np.asarray(Image.open(p)) for p in (tmp_path / "api.png", out / "figure.png"))
    assert np.array_equal(api, run)


def test_export_and_animate_a_saved_run(cli, tmp_path):
    pytest.importorskip("mcap")
    out = tmp_path / "run"
    assert cli("run", "--duration", "0.5", "--out", str(out))[0] == 0
    code, _, err = cli("export", str(out), "--format", "mcap")
    assert code == 0, err
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as stream:
        assert make_reader(stream).get_summary().statistics.message_count == 4 * (4 * 10 + 2) + 3 * 11 + 1
    code, _, err = cli("animate", str(out))
    assert code == 0, err
    from PIL import Image

    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 6  # 0.5 s every 0.1 s, the final state included


def test_saved_run_commands_reject_bad_input(cli, tmp_path):
    for command in ("plot", "view", "animate", "export"):
        code, _, err = cli(command, str(tmp_path / "nothing"))
        assert code == 2 and err.startswith("error: ") and "no such run folder" in err, (command, err)
    code, _, err = cli("export", str(tmp_path), "--format", "csv")
    assert code == 2 and "mcap" in err
    code, _, err = cli("run", "--view", "--duration", "0.2")
    assert code == 2 and err.startswith("error: --view") and "--out" in err


def test_run_json_prints_the_metrics_only(cli, tmp_path):
    code, out, err = cli("run", "--duration", "0.3", "--json", "--out", str(tmp_path / "r"))
    assert code == 0, err
    metrics = json.loads(out)
    assert metrics == json.loads((tmp_path / "r" / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["steps"] == 6 and isinstance(metrics["seed"], int)


def test_compare_seed_gives_the_sweep_seeds(cli, tmp_path):
    from formation_mpc.experiments.sweep import run_seed

    code, _, err = cli("compare", "--strategies", "single", "--paths", "straight", "--duration", "0.2",
                       "--seed", "7", "--out", str(tmp_path))
    assert code == 0, err
    metrics = json.loads((tmp_path / "single_straight" / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["seed"] == run_seed(7, "single", "straight", 0)
    assert f"{metrics['seed']}" in (tmp_path / "summary.csv").read_text(encoding="utf-8")


def test_version_and_module_entry_point():
    from formation_mpc import __version__

    done = subprocess.run([sys.executable, "-m", "formation_mpc", "--version"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == f"formation-mpc {__version__}"
    helped = subprocess.run([sys.executable, "-m", "formation_mpc", "--help"], capture_output=True, text=True,
                            timeout=120)
    assert helped.returncode == 0
    for command in ("run", "view", "plot", "animate", "export"):
        assert command in helped.stdout


def test_package_files_ship():
    import formation_mpc

    root = Path(formation_mpc.__file__).parent
    assert (root / "py.typed").is_file()
    repo = root.parents[1]
    for name in ("paper_single.toml", "paper_dual.toml", "rigid_dual.toml"):
        assert (root / "configs" / name).is_file()
    # a source checkout: every config file of the repository is in the package, the same bytes
    for source in sorted((repo / "configs").glob("*.toml")):
        assert (root / "configs" / source.name).read_bytes() == source.read_bytes(), source.name
    citation = (repo / "CITATION.cff")
    if citation.is_file():
        text = citation.read_text(encoding="utf-8")
        assert "Collaborative Transport Using Warehouse Robots with Model Predictive Control" in text


def test_a_run_with_a_world_and_body_radii_loads_back(tmp_path):
    world = tmp_path / "aisle.toml"
    world.write_text(
        '[arena]\nx_min = -3.0\ny_min = -4.0\nx_max = 25.0\ny_max = 4.0\n\n'
        '[[racks]]\nname = "north"\nx_min = 2.0\ny_min = 1.5\nx_max = 18.0\ny_max = 2.5\n',
        encoding="utf-8",
    )
    result = simulate(strategy="dual", path="straight", duration_s=0.5, world=world)
    result.save(tmp_path / "run")
    loaded = RunResult.load(tmp_path / "run")
    assert loaded.scenario.world is not None
    np.testing.assert_array_equal(loaded.scenario.world.racks, result.scenario.world.racks)
    np.testing.assert_array_equal(loaded.scenario.world.arena, result.scenario.world.arena)
    assert loaded.scenario.world.names == ("north",)
    assert_same_log(result.log, loaded.log)
    # the racks and the arena are in the view and in the MCAP scene
    from formation_mpc.outputs.view import view_figure

    names = [t.get("name") for t in view_figure(loaded.scenario, loaded.log)["data"]]
    assert "racks" in names and "arena walls" in names
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    from formation_mpc.outputs.export_mcap import write_mcap

    write_mcap(loaded.scenario, loaded.log, tmp_path / "run.mcap")
    with open(tmp_path / "run.mcap", "rb") as stream:
        messages = make_reader(stream).iter_messages(topics=["/paths"])
        paths = json.loads(next(messages)[2].data)
    lines = paths["entities"][0]["lines"]
    assert len(lines) == 1 + 4 + 2  # centreline, four offset paths, the rack, the arena
    rack = {(p["x"], p["y"]) for p in lines[5]["points"]}
    assert rack == {(2.0, 1.5), (18.0, 1.5), (18.0, 2.5), (2.0, 2.5)}
