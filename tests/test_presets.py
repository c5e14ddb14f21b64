"""Named presets: every file loads and validates, the paper ones are Table I, bad names fail cleanly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation_mpc.settings.presets import expand, load_preset, preset_dir, preset_names, preset_settings
from formation_mpc.settings.schema import paper_config, resolve_settings, tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_presets() -> None:
    assert {"paper-single", "paper-dual", "rigid-dual", "paper-scripts-single", "paper-scripts-dual",
            "paper-scripts"} <= set(preset_names())


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_loads_validates_and_says_what_it_is(name: str) -> None:
    text = (preset_dir() / f"{name}.toml").read_text(encoding="utf-8")
    assert text.startswith(f"# {name}: ")
    assert "How it was found" in text
    for member in expand(name):
        settings = preset_settings(name, member.strategy)
        assert settings.strategy.name == member.strategy


def test_paper_presets_are_table_one_and_rigid_dual_is_the_config_file() -> None:
    assert preset_settings("paper-single") == paper_config("single")
    assert preset_settings("paper-dual") == paper_config("dual")
    assert preset_settings("rigid-dual") == resolve_settings("dual", ROOT / "configs" / "rigid_dual.toml")


def test_group_preset_picks_the_member_of_the_strategy() -> None:
    assert load_preset("paper-scripts").members == ("paper-scripts-single", "paper-scripts-dual")
    assert preset_settings("paper-scripts", "dual") == preset_settings("paper-scripts-dual")
    single = resolve_settings("single", preset="paper-scripts", overrides=["mpc.horizon=6"])
    assert single.mpc.horizon == 6 and single.strategy.unlock_rule == "scripts"
    for strategy in ("single", "dual"):  # the authors' robots were points: no safety layer, default bodies
        scripts = preset_settings("paper-scripts", strategy)
        assert not (scripts.safety.avoidance or scripts.safety.filter or scripts.safety.stop_on_contact)
        assert scripts.robot == paper_config(strategy).robot
        assert preset_settings(f"paper-{strategy}").safety == paper_config(strategy).safety


def test_presets_ship_as_package_data() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "settings/presets/*.toml" in data["tool"]["setuptools"]["package-data"]["formation_mpc"]


def test_unknown_preset_is_one_line_with_a_suggestion(cli) -> None:
    code, out, err = cli("run", "--preset", "paper-scrips")
    assert code == 2 and out == ""
    assert err.strip() == "error: --preset: unknown preset 'paper-scrips' (did you mean 'paper-scripts'?)"


def test_presets_command_lists_one_line_each(cli) -> None:
    code, out, _ = cli("presets")
    assert code == 0
    lines = out.strip().splitlines()
    assert [line.split()[0] for line in lines] == preset_names()


def test_run_with_a_preset_uses_its_settings(cli, tmp_path: Path) -> None:
    code, out, err = cli("run", "--preset", "paper-scripts-dual", "--path", "curved", "--duration", "1",
                         "--out", str(tmp_path / "run"))
    assert code == 0, err
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["strategy"] == "dual"
    config = tomllib.loads((tmp_path / "run" / "config.toml").read_text())
    assert config["speed"]["leader_floor"] == 2.5 and config["path"]["sampling"] == "parameter"


def test_compare_takes_the_strategies_from_the_preset(cli, tmp_path: Path) -> None:
    code, out, err = cli("compare", "--preset", "paper-scripts", "--paths", "straight", "--duration", "0.5",
                         "--out", str(tmp_path))
    assert code == 0, err
    assert (tmp_path / "single_straight").is_dir() and (tmp_path / "dual_straight").is_dir()


def test_reproduce_with_a_preset_writes_three_columns(cli, tmp_path: Path) -> None:
    code, out, err = cli("reproduce", "--preset", "paper-scripts", "--duration", "0.5", "--no-plot",
                         "--no-animate", "--out", str(tmp_path))
    assert code == 0, err
    report = (tmp_path / "report.md").read_text()
    assert "| configuration | path | quantity | paper | paper-scripts | default |" in report
    assert "| **held** | | 9 of 9 |" in report
    assert (tmp_path / "summary.csv").is_file() and (tmp_path / "single_turn").is_dir()
    assert "findings reproduced" in out


# Table II and III of the paper; the judged tolerances of the paper-scripts preset
PAPER = {
    ("single", "straight"): (12.1, 0.0469, 0.2150), ("single", "turn"): (14.8, 0.0706, 0.4019),
    ("single", "curved"): (14.1, 0.1007, 0.4794), ("dual", "straight"): (21.7, 0.0362, 0.0768),
    ("dual", "turn"): (19.4, 0.0621, 0.4674), ("dual", "curved"): (22.8, 0.0590, 0.1372),
}


def test_paper_scripts_preset_reproduces_the_papers_results(cli, tmp_path: Path) -> None:
    import csv

    code, out, err = cli("reproduce", "--preset", "paper-scripts", "--no-plot", "--no-animate",
                         "--no-columns", "--out", str(tmp_path))
    assert code == 0, err
    held = int(out.strip().splitlines()[-1].split()[0])
    assert held >= 8
    with (tmp_path / "summary.csv").open() as handle:
        rows = {(r["strategy"], r["path"]): r for r in csv.DictReader(handle)}
    # point robots in the scripts: with 0.15 m bodies two single-leader runs touch, and go on to the goal
    collisions = {("single", "straight"), ("single", "curved")}
    assert {k for k, r in rows.items() if r["outcome"] == "collision"} == collisions
    assert all(r["outcome"] == "goal" for k, r in rows.items() if k not in collisions)
    for key, (time_s, mean, peak) in PAPER.items():
        r = rows[key]
        reached = r["time_to_goal_s"] or r["goal_reached_s"]
        assert abs(float(reached) / time_s - 1) <= 0.15, key
        assert abs(float(r["formation_deviation_mean_m"]) - mean) <= 0.015, key
        assert abs(float(r["formation_deviation_max_m"]) - peak) <= 0.1, key


def test_sweep_needs_strategies_or_a_preset(cli, tmp_path: Path) -> None:
    code, out, err = cli("sweep", "--paths", "straight", "--runs", "1", "--out", str(tmp_path / "s"))
    assert code == 2 and err.startswith("error: --strategies:")
    assert not (tmp_path / "s").exists()
