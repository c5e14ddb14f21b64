"""Settings: TOML files, ``--set`` overrides, validation messages, round trips."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from formation_mpc.errors import ConfigError, InputError
from formation_mpc.settings.schema import (
    Settings,
    paper_config,
    parse_set,
    resolve_settings,
    to_toml,
)

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def write(tmp_path: Path, text: str, name: str = "run.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- the paper's config files ------------------------------------------------------------


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_paper_config_files_equal_paper_config(strategy: str) -> None:
    path = CONFIGS / f"paper_{strategy}.toml"
    assert path.is_file()
    assert resolve_settings(None, path) == paper_config(strategy)
    assert path.read_text(encoding="utf-8").startswith("#")


def test_paper_config_table_one_columns() -> None:
    single, dual = paper_config("single"), paper_config("dual")
    assert single.weights.q == (500.0, 500.0, 20.0, 1.0)
    assert dual.weights.q == (1000.0, 1000.0, 20.0, 1.0)
    assert single.weights.qf == single.weights.q and dual.weights.qf == dual.weights.q
    assert (single.weights.formation_x, dual.weights.formation_x) == (1000.0, 8000.0)
    assert (single.weights.formation_theta, dual.weights.formation_theta) == (500.0, 1000.0)
    for s in (single, dual):
        assert s.weights.r == (0.1, 0.1) and s.weights.rd == (0.5, 1.0)
        assert s.weights.formation_y == 3000.0 and s.weights.lateral == 300.0
        assert s.weights.velocity == 5.0
        assert (s.mpc.horizon, s.mpc.dt) == (5, 0.05)
        assert (s.limits.v_max, s.limits.a_max, s.limits.domega_max) == (5.0, 5.0, 5.0)
        assert s.limits.omega_max == pytest.approx(math.radians(120.0))
    assert (single.strategy.name, dual.strategy.name) == ("single", "dual")


# -- unknown names -------------------------------------------------------------------------


def test_unknown_section_suggests_the_nearest(tmp_path: Path) -> None:
    path = write(tmp_path, "[mcp]\nhorizon = 8\n")
    with pytest.raises(ConfigError, match=r"unknown section \[mcp\].*did you mean 'mpc'") as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)
    with pytest.raises(ConfigError, match=r"^unknown section \[wieghts\].*did you mean 'weights'"):
        resolve_settings(None, None, ["wieghts.q=[1, 1, 1, 1]"])


def test_unknown_key_suggests_the_nearest(tmp_path: Path) -> None:
    path = write(tmp_path, "[mpc]\nhorizn = 8\n")
    with pytest.raises(ConfigError, match=r"unknown key mpc\.horizn.*did you mean 'horizon'") as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)
    with pytest.raises(ConfigError, match=r"unknown key limits\.vmax.*did you mean 'v_max'"):
        resolve_settings(None, None, ["limits.vmax=4"])


def test_unknown_key_without_a_close_match_has_no_suggestion() -> None:
    with pytest.raises(ConfigError) as err:
        resolve_settings(None, None, ["goal.zzzzzzzz=1"])
    assert "unknown key goal.zzzzzzzz" in str(err.value)
    assert "did you mean" not in str(err.value)


def test_config_error_is_an_input_error() -> None:
    assert issubclass(ConfigError, InputError)


# -- types ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("assignment", "field", "expected"),
    [
        ('mpc.dt="fast"', "mpc.dt", "a number"),
        ("mpc.dt=fast", "mpc.dt", "a number"),
        ("mpc.dt=true", "mpc.dt", "a number"),
        ("mpc.horizon=true", "mpc.horizon", "a whole number"),
        ("mpc.horizon=2.5", "mpc.horizon", "a whole number"),
        ("weights.q=[1, 2, 3]", "weights.q", "4 numbers"),
        ("weights.r=[1, 2, 3]", "weights.r", "2 numbers"),
        ("weights.q=5", "weights.q", "a list of 4 numbers"),
        ('weights.q=[1, 2, "x", 4]', "weights.q", "number"),
        ("strategy.lookahead_speed=7", "strategy.lookahead_speed", "a string"),
        ("strategy.peer_coupling=fulll", "strategy.peer_coupling", "one of paper, full"),
        ("limits.v_max=nan", "limits.v_max", "a finite number"),
    ],
)
def test_wrong_types_name_the_field(assignment: str, field: str, expected: str) -> None:
    with pytest.raises(ConfigError) as err:
        resolve_settings(None, None, [assignment])
    message = str(err.value)
    assert field in message
    assert expected in message
    assert "\n" not in message


def test_wrong_type_in_a_file_names_file_and_field(tmp_path: Path) -> None:
    path = write(tmp_path, '[limits]\na_max = "strong"\n')
    with pytest.raises(ConfigError, match="limits.a_max: expected a number") as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)


def test_section_that_is_not_a_table(tmp_path: Path) -> None:
    path = write(tmp_path, "mpc = 3\n")
    with pytest.raises(ConfigError, match=r"\[mpc\] must be a table"):
        resolve_settings(None, path)


# -- --set parsing -------------------------------------------------------------------------


def test_set_values_are_parsed_as_toml() -> None:
    data = parse_set(
        [
            "mpc.horizon=10",
            "mpc.dt=0.1",
            "weights.q = [1, 2.5, 3, 4]",
            'strategy.peer_coupling="full"',
            "strategy.lookahead_speed=reference",
            "path.spline_bc=not-a-knot",
            "speed.cruise=2e0",
        ]
    )
    assert data["mpc"] == {"horizon": 10, "dt": 0.1}
    assert type(data["mpc"]["horizon"]) is int and type(data["mpc"]["dt"]) is float
    assert data["weights"]["q"] == [1, 2.5, 3, 4]
    assert data["strategy"] == {"peer_coupling": "full", "lookahead_speed": "reference"}
    assert data["path"]["spline_bc"] == "not-a-knot"
    assert data["speed"]["cruise"] == 2.0


def test_set_overrides_reach_the_settings() -> None:
    s = resolve_settings(
        "dual",
        None,
        ["mpc.horizon=10", "weights.q=[1, 2, 3, 4]", "strategy.peer_coupling=full", "limits.v_max=4"],
    )
    assert s.mpc.horizon == 10 and isinstance(s.mpc.horizon, int)
    assert s.weights.q == (1.0, 2.0, 3.0, 4.0)
    assert all(isinstance(w, float) for w in s.weights.q)
    assert s.strategy.peer_coupling == "full"
    assert s.limits.v_max == 4.0
    # everything else is the dual column of Table I
    assert s.weights.formation_x == 8000.0
    assert s.strategy.name == "dual"


@pytest.mark.parametrize("item", ["mpc.horizon", "horizon=5", "a.b.c=1", ".dt=1", "mpc.=1"])
def test_malformed_set_items(item: str) -> None:
    with pytest.raises(ConfigError, match="--set"):
        parse_set([item])


# -- partial files and strategy choice -----------------------------------------------------


def test_partial_file_keeps_defaults(tmp_path: Path) -> None:
    path = write(tmp_path, "[mpc]\nhorizon = 8\n\n[goal]\nmax_time_s = 30\n")
    s = resolve_settings(None, path)
    base = paper_config("single")
    expected = dataclasses.replace(
        base,
        mpc=dataclasses.replace(base.mpc, horizon=8),
        goal=dataclasses.replace(base.goal, max_time_s=30.0),
    )
    assert s == expected


def test_strategy_in_file_picks_its_table_column(tmp_path: Path) -> None:
    path = write(tmp_path, '[strategy]\nname = "dual"\n')
    assert resolve_settings(None, path) == paper_config("dual")
    # --strategy wins over the file and takes its column as the base
    assert resolve_settings("single", path).strategy.name == "single"


def test_set_wins_over_file(tmp_path: Path) -> None:
    path = write(tmp_path, "[mpc]\nhorizon = 8\n")
    assert resolve_settings(None, path, ["mpc.horizon=12"]).mpc.horizon == 12


def test_unknown_strategy_is_rejected() -> None:
    with pytest.raises(ConfigError, match="strategy.*'duall'.*did you mean 'dual'"):
        resolve_settings("duall")
    with pytest.raises(ConfigError, match="strategy.*one of single, dual.*got 7"):
        resolve_settings(None, None, ["strategy.name=7"])


# -- value checks --------------------------------------------------------------------------


def test_v_min_above_v_max_is_rejected() -> None:
    pattern = r"^limits\.v_min: expected .*limits\.v_max = 5\.0, got 6\.0$"
    with pytest.raises(ConfigError, match=pattern):
        resolve_settings(None, None, ["limits.v_min=6"])


@pytest.mark.parametrize(
    ("assignment", "field"),
    [
        ("mpc.dt=0", "mpc.dt"),
        ("mpc.dt=-0.05", "mpc.dt"),
        ("mpc.horizon=0", "mpc.horizon"),
        ("mpc.horizon=-3", "mpc.horizon"),
        ("limits.a_max=0", "limits.a_max"),
        ("weights.r=[0, 0.1]", "weights.r"),
        ("speed.cruise=6", "speed.cruise"),
        ("goal.tolerance=0", "goal.tolerance"),
    ],
)
def test_out_of_range_values_name_the_field(assignment: str, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        resolve_settings(None, None, [assignment])
    assert str(err.value).startswith(f"{field}: expected")


def test_valid_edge_values_are_accepted() -> None:
    s = resolve_settings(None, None, ["mpc.horizon=1", "mpc.dt=1", "limits.v_min=0", "path.search_window=50"])
    assert (s.mpc.horizon, s.mpc.dt, s.limits.v_min) == (1, 1.0, 0.0)


# -- round trips and files -----------------------------------------------------------------


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_to_toml_round_trips(tmp_path: Path, strategy: str) -> None:
    changed = resolve_settings(
        strategy,
        None,
        [
            "mpc.horizon=9",
            "mpc.dt=0.03",
            "weights.q=[1.5, 2.25, 3.125, 0.1]",
            "limits.omega_max=1.2345678901234567",
            "strategy.lookahead_speed=reference",
            "path.spline_bc=not-a-knot",
        ],
    )
    for settings in (changed, paper_config(strategy), Settings()):
        path = write(tmp_path, to_toml(settings), name=f"{strategy}.toml")
        assert resolve_settings(None, path) == settings


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="no such config file") as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)


def test_binary_file_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError) as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "text", ["[mpc\nhorizon = 5\n", "[mpc]\nhorizon = \n", "[mpc]\nhorizon = 5\nhorizon = 6\n"]
)
def test_malformed_toml_is_rejected(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, text, name="bad.toml")
    with pytest.raises(ConfigError, match="invalid TOML") as err:
        resolve_settings(None, path)
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)
