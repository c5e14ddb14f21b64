"""Bad input wherever it enters: one ``error:`` line naming what and where, exit 2, nothing written.

Every case runs the real command line in a subprocess and checks: exit status
2, the last line of stderr starts with ``error:`` and names the file, line,
field or option (a regular expression per case), exactly one ``error:``
line, no traceback anywhere, and nothing written into ``--out``. A few
library-level tests cover the same checks through the Python API.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from formation_mpc.errors import ConfigError, InputError
from formation_mpc.settings.schema import paper_config
from formation_mpc.world.scenarios import (
    BUILTIN_WAYPOINTS,
    WaypointWarning,
    checked_waypoints,
    clean_waypoints,
    load_waypoints_csv,
)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``python -m formation_mpc.cli ARGS`` and capture its output."""
    return subprocess.run(
        [sys.executable, "-m", "formation_mpc.cli", *args],
        cwd=cwd, capture_output=True, text=True, timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def csv_text(*rows: str, header: str = "x,y") -> bytes:
    return ("\n".join([header, *rows]) + "\n").encode()


def circle_csv(radius: float, count: int = 40) -> bytes:
    """A straight lead-in, then a quarter circle of ``radius`` m to the left, then a straight exit."""
    phi = np.linspace(0.0, np.pi / 2, count)
    arc = [(5.0 + radius * math.sin(p), radius * (1 - math.cos(p))) for p in phi]
    points = [(0.0, 0.0), (2.5, 0.0), *arc, (5.0 + radius, radius + 2.5), (5.0 + radius, radius + 5.0)]
    return csv_text(*(f"{x:.6f},{y:.6f}" for x, y in points))


# files the cases refer to; "dir.csv" becomes a folder
FILES: dict[str, bytes] = {
    "empty.csv": b"",
    "blank.csv": b"\n\n  \n",
    "binary.csv": bytes(range(256)),
    "latin1.csv": "x,y\n0,0\n5,0\ncaf\xe9,1\n".encode("latin-1"),
    "header.csv": csv_text("0,0", "5,0", header="east,north"),
    "header_only.csv": csv_text(),
    "one.csv": csv_text("0,0"),
    "columns.csv": csv_text("0,0", "5,0,1", "10,0"),
    "nan.csv": csv_text("0,0", "nan,1", "10,0"),
    "inf.csv": csv_text("0,0", "5,-inf", "10,0"),
    "word.csv": csv_text("0,0", "5,north", "10,0"),
    "huge.csv": csv_text("0,0", "1e9,0"),
    "repeats_only.csv": csv_text("3,4", "3,4", "3,4"),
    "back.csv": csv_text("0,0", "5,0", "10,0", "4,0"),
    "short.csv": csv_text("0,0", "0.3,0"),
    "hairpin.csv": csv_text("0,0", "10,0", "9,0.5", "0,1"),
    "tight.csv": circle_csv(0.2),
    "cusp.csv": csv_text("0,0", "1,0", "1.05,0.5", "0.9,0", "2,0"),
    "far.csv": csv_text("0,0", "90000,0", "90000,90000", "0,90000", "0,1000"),
    "quote.csv": b'x,y\n0,0\n"5,0\n10,0\n',
    "empty.toml": b"",
    "binary.toml": b"\x00\x01\x02[mpc]\n",
    "bad.toml": b"[mpc\nhorizon = 5\n",
    "duplicate.toml": b"[mpc]\nhorizon = 5\nhorizon = 6\n",
    "section.toml": b"[mcp]\nhorizon = 5\n",
    "key.toml": b"[mpc]\nhorizn = 5\n",
    "type.toml": b'[mpc]\ndt = "fast"\n',
    "table.toml": b"mpc = 5\n",
    "bounds.toml": b"[limits]\nv_min = 3.0\nv_max = 2.0\n",
    "weight.toml": b"[weights]\nformation_x = 1e30\n",
    "vector.toml": b"[weights]\nq = [1.0, 2.0]\n",
    "a_file": b"not a folder\n",
}

RUN = ("run", "--duration", "1")

# (id, arguments, pattern the error line must match); OUT stands for the --out folder
CASES: list[tuple[str, tuple[str, ...], str]] = [
    # waypoint files
    ("csv-missing", (*RUN, "--path", "missing.csv"), r"missing\.csv: no such waypoint file"),
    ("csv-folder", (*RUN, "--path", "dir.csv"), r"dir\.csv: is a folder"),
    ("csv-empty", (*RUN, "--path", "empty.csv"), r"empty\.csv: empty file, expected a header x,y"),
    ("csv-blank-lines", (*RUN, "--path", "blank.csv"), r"blank\.csv: empty file"),
    ("csv-binary", (*RUN, "--path", "binary.csv"), r"binary\.csv: binary file"),
    ("csv-not-utf8", (*RUN, "--path", "latin1.csv"), r"latin1\.csv: not UTF-8 text"),
    ("csv-header", (*RUN, "--path", "header.csv"),
     r"header\.csv:1: expected the header x,y, got 'east,north'"),
    ("csv-header-only", (*RUN, "--path", "header_only.csv"),
     r"header_only\.csv: expected at least 2 waypoints"),
    ("csv-one-waypoint", (*RUN, "--path", "one.csv"),
     r"one\.csv: expected at least 2 distinct waypoints, got 1"),
    ("csv-columns", (*RUN, "--path", "columns.csv"), r"columns\.csv:3: expected 2 values x,y, got 3"),
    ("csv-nan", (*RUN, "--path", "nan.csv"), r"nan\.csv:3: x must be finite, got 'nan'"),
    ("csv-inf", (*RUN, "--path", "inf.csv"), r"inf\.csv:3: y must be finite, got '-inf'"),
    ("csv-word", (*RUN, "--path", "word.csv"), r"word\.csv:3: y is not a number: 'north'"),
    ("csv-huge", (*RUN, "--path", "huge.csv"), r"huge\.csv:3: x = 1e\+09 m is beyond \+/-100000 m"),
    ("csv-quote", (*RUN, "--path", "quote.csv"), r"quote\.csv:3: expected 2 values x,y, got 1"),
    ("csv-repeats-only", (*RUN, "--path", "repeats_only.csv"),
     r"repeats_only\.csv: expected at least 2 distinct"),
    ("csv-doubles-back", (*RUN, "--path", "back.csv"), r"back\.csv:4: the path doubles back .* 180 deg"),
    ("csv-cusp", (*RUN, "--path", "cusp.csv"), r"cusp\.csv: the spline turns by \d+ deg within one sample"),
    ("csv-too-long", (*RUN, "--path", "far.csv"), r"far\.csv: the path is at least .* than 200000 samples"),
    ("path-too-short", (*RUN, "--path", "short.csv"), r"short\.csv: the path is 0\.30 m long, too short"),
    ("turn-too-sharp", (*RUN, "--path", "hairpin.csv"),
     r"hairpin\.csv: the turn near s = .* half-width 0\.250 m"),
    ("turn-tighter-than-formation", (*RUN, "--path", "tight.csv"),
     r"tight\.csv: the turn .* radius of 0\.19\d m"),
    ("path-unknown-name", (*RUN, "--path", "stright"), r"path: unknown built-in path 'stright'"),
    ("path-empty-name", (*RUN, "--path", ""), r"path: expected one of straight, .* got ''"),
    # config files
    ("toml-missing", (*RUN, "--config", "missing.toml"), r"missing\.toml: no such config file"),
    ("toml-folder", (*RUN, "--config", "dir.csv"), r"dir\.csv: is a folder"),
    ("toml-binary", (*RUN, "--config", "binary.toml"), r"binary\.toml: binary file"),
    ("toml-malformed", (*RUN, "--config", "bad.toml"), r"bad\.toml: invalid TOML: .*line 1"),
    ("toml-duplicate-key", (*RUN, "--config", "duplicate.toml"), r"duplicate\.toml: invalid TOML"),
    ("toml-unknown-section", (*RUN, "--config", "section.toml"),
     r"unknown section \[mcp\] \(did you mean 'mpc'\?\)"),
    ("toml-unknown-key", (*RUN, "--config", "key.toml"),
     r"key\.toml: unknown key mpc\.horizn \(did you mean"),
    ("toml-wrong-type", (*RUN, "--config", "type.toml"),
     r"type\.toml: mpc\.dt: expected a number, got 'fast'"),
    ("toml-not-a-table", (*RUN, "--config", "table.toml"), r"table\.toml: \[mpc\] must be a table"),
    ("toml-contradiction", (*RUN, "--config", "bounds.toml"), r"bounds\.toml: limits\.v_min: expected below"),
    ("toml-absurd-weight", (*RUN, "--config", "weight.toml"),
     r"weight\.toml: weights\.formation_x: expected"),
    ("toml-vector-length", (*RUN, "--config", "vector.toml"),
     r"vector\.toml: weights\.q: expected 4 numbers"),
    # --set
    ("set-no-equals", (*RUN, "--set", "mpc.horizon"), r"--set 'mpc\.horizon': expected section\.field=value"),
    ("set-bad-key", (*RUN, "--set", "horizon=5"), r"expected a key of the form section\.field"),
    ("set-unknown-key", (*RUN, "--set", "mpc.horizonn=3"),
     r"unknown key mpc\.horizonn \(did you mean 'horizon'"),
    ("set-dt-zero", (*RUN, "--set", "mpc.dt=0"), r"--set mpc\.dt: expected a value in \[0\.0001, 1\] s, got"),
    ("set-dt-negative", (*RUN, "--set", "mpc.dt=-0.05"),
     r"--set mpc\.dt: expected a value in \[0\.0001, 1\] s, got"),
    ("set-dt-absurd", (*RUN, "--set", "mpc.dt=1e9"),
     r"--set mpc\.dt: expected a value in \[0\.0001, 1\] s, got 1000000000\.0"),
    ("set-dt-nan", (*RUN, "--set", "mpc.dt=nan"), r"--set mpc\.dt: expected a finite number"),
    ("set-horizon-zero", (*RUN, "--set", "mpc.horizon=0"),
     r"--set mpc\.horizon: expected a value in \[1, 200\], got 0"),
    ("set-horizon-absurd", (*RUN, "--set", "mpc.horizon=1000000"),
     r"--set mpc\.horizon: expected a value in \[1, 200\], got 1000000"),
    ("set-horizon-fraction", (*RUN, "--set", "mpc.horizon=2.5"),
     r"mpc\.horizon: expected a whole number, got 2\.5"),
    ("set-horizon-word", (*RUN, "--set", "mpc.horizon=abc"),
     r"mpc\.horizon: expected a whole number, got 'abc'"),
    ("set-max-time-zero", (*RUN, "--set", "goal.max_time_s=0"),
     r"--set goal\.max_time_s: expected a value in \(0, 1e6\] s"),
    ("set-duration-absurd", (*RUN, "--set", "goal.max_time_s=1e9"), r"--set goal\.max_time_s: expected"),
    ("set-weight-absurd", (*RUN, "--set", "weights.lateral=1e30"),
     r"--set weights\.lateral: expected .*1e12"),
    ("set-weight-large", (*RUN, "--set", "weights.velocity=1e11"),
     r"--set weights\.velocity: expected a value in \[0, 1e9\]"),
    ("set-v-min-above-v-max", (*RUN, "--set", "limits.v_min=6"), r"--set limits\.v_min: expected below"),
    ("set-v-min-no-stop", (*RUN, "--set", "limits.v_min=0.3"),
     r"limits\.v_min: expected below goal\.stop_speed"),
    ("set-ds-absurd", (*RUN, "--set", "path.ds=1e-9"),
     r"--set path\.ds: expected a value in \[0\.001, 1\] m"),
    ("set-iterations-absurd", (*RUN, "--set", "mpc.max_iterations=1000000"),
     r"mpc\.max_iterations: expected a value in \[1, 100\]"),
    ("set-choice", (*RUN, "--set", "path.spline_bc=cubic"), r"path\.spline_bc: expected one of natural"),
    # options
    ("duration-zero", ("run", "--duration", "0"), r"--duration: expected a positive number of seconds"),
    ("duration-negative", ("run", "--duration", "-1"), r"--duration: expected a positive number"),
    ("duration-nan", ("run", "--duration", "nan"), r"--duration: expected a positive number"),
    ("duration-inf", ("run", "--duration", "inf"), r"--duration: expected a positive number"),
    ("duration-word", ("run", "--duration", "soon"), r"formation-mpc run: Invalid value for '--duration'"),
    ("strategy-unknown", (*RUN, "--strategy", "triple"), r"strategy\.name: expected one of single, dual"),
    ("backend-unknown", (*RUN, "--backend", "fast"), r"--backend: expected one of dense, cvxpy"),
    ("option-unknown", ("run", "--bogus", "1"), r"formation-mpc run: No such option: --bogus"),
    ("option-no-value", ("run", "--path"), r"Option '--path' requires an argument"),
    ("command-unknown", ("fly",), r"No such command 'fly'"),
    ("out-is-a-file", (*RUN, "--out", "a_file"), r"--out: a_file exists and is not a folder"),
    ("out-under-a-file", (*RUN, "--out", "a_file/run"), r"--out: cannot make the folder a_file/run"),
    ("seed-negative", (*RUN, "--seed", "-1"), r"--seed: expected a whole number from 0"),
    # compare and sweep
    ("compare-strategy", ("compare", "--strategies", "single,triple", "--out", "OUT"),
     r"--strategies: unknown"),
    ("sweep-runs-zero", ("sweep", "--strategies", "single", "--paths", "straight", "--runs", "0", "--out",
     "OUT"),
     r"--runs: expected 1 to 1000000 runs, got 0"),
    ("sweep-no-runs", ("sweep", "--strategies", "single", "--paths", "straight", "--out", "OUT"),
     r"Missing option '--runs'"),
    ("sweep-repeated", ("sweep", "--strategies", "single,single", "--paths", "straight", "--runs", "1",
     "--out", "OUT"),
     r"--strategies: single listed twice"),
    ("sweep-same-path", ("sweep", "--strategies", "single", "--paths", "sub/turn.csv,./sub/turn.csv",
     "--runs", "1", "--out", "OUT"),
     r"--paths: sub/turn\.csv and \./sub/turn\.csv are the same path, listed twice"),
    ("sweep-engine", ("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1", "--engine",
     "spark", "--out", "OUT"),
     r"--engine: expected local or dask, got 'spark'"),
    ("sweep-scheduler-local", ("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1",
     "--engine", "local", "--scheduler", "tcp://127.0.0.1:1", "--out", "OUT"),
     r"--scheduler: a Dask scheduler needs --engine dask"),
    ("sweep-workers", ("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1",
     "--workers", "0", "--out", "OUT"),
     r"--workers: expected 1 to \d+ worker processes"),
    ("sweep-bad-path", ("sweep", "--strategies", "single", "--paths", "straight,back.csv", "--runs", "1",
     "--out", "OUT"),
     r"back\.csv:4: the path doubles back"),
    ("sweep-bad-set", ("sweep", "--strategies", "single", "--paths", "straight", "--runs", "1", "--set",
     "mpc.dt=0", "--out", "OUT"),
     r"--set mpc\.dt: expected a value in \[0\.0001, 1\] s, got"),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bad_input")
    for name, data in FILES.items():
        (root / name).write_bytes(data)
    (root / "dir.csv").mkdir()
    (root / "sub").mkdir()
    (root / "sub" / "turn.csv").write_bytes(csv_text("0,0", "5,0", "10,0"))
    return root


@pytest.mark.parametrize(("args", "pattern"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_error_line_exit_2_and_nothing_written(
    workdir: Path, tmp_path: Path, args: tuple[str, ...], pattern: str
) -> None:
    out = tmp_path / "out"
    argv = [str(out) if a == "OUT" else a for a in args]
    if "--out" not in argv:
        argv[1:1] = ["--out", str(out)]
    result = cli(*argv, cwd=workdir)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines, "nothing on stderr"
    assert lines[-1].startswith("error: "), result.stderr
    assert sum(line.startswith("error:") for line in lines) == 1, result.stderr
    assert re.search(pattern, lines[-1]), f"{lines[-1]!r} does not match {pattern!r}"
    assert "Traceback" not in result.stderr + result.stdout
    assert not out.exists() or not any(out.iterdir()), sorted(p.name for p in out.iterdir())


def test_an_empty_config_file_means_the_defaults(workdir: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = cli(*RUN, "--config", "empty.toml", "--out", str(out), cwd=workdir)
    assert result.returncode == 0, result.stderr
    assert (out / "metrics.json").is_file()


def test_repeated_waypoints_are_dropped_with_a_warning_line(workdir: Path, tmp_path: Path) -> None:
    (tmp_path / "repeats.csv").write_bytes(csv_text("0,0", "5,0", "5,0", "10,0", "15,0", "15,0"))
    out = tmp_path / "out"
    result = cli(*RUN, "--path", "repeats.csv", "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    warning_lines = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert warning_lines == [
        "warning: repeats.csv:4: dropped waypoint (5, 0), a repeat of the one before",
        "warning: repeats.csv:7: dropped waypoint (15, 0), a repeat of the one before",
    ]
    assert "WaypointWarning" not in result.stderr  # shown as a CLI line, not Python's warning format
    assert (out / "metrics.json").is_file()


# -- the same checks through the library ------------------------------------------------------


def test_clean_waypoints_drops_exact_repeats_only_and_names_their_lines() -> None:
    points = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0], [5.0, 1e-9], [5.0, 1e-9], [10.0, 1.0]])
    with pytest.warns(WaypointWarning) as caught:
        cleaned = clean_waypoints(points, source="w.csv", lines=[2, 3, 4, 5, 6, 8])
    np.testing.assert_array_equal(cleaned, points[[0, 2, 3, 5]])
    assert [str(w.message).split(":")[:2] for w in caught] == [["w.csv", "3"], ["w.csv", "6"]]


def test_clean_waypoints_without_repeats_warns_nothing() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cleaned = clean_waypoints(BUILTIN_WAYPOINTS["turn"])
    np.testing.assert_array_equal(cleaned, np.array(BUILTIN_WAYPOINTS["turn"]))


@pytest.mark.parametrize(
    ("turn_deg", "refused"), [(150.0, False), (169.0, False), (171.0, True), (180.0, True)]
)
def test_doubling_back_is_refused_beyond_170_degrees(turn_deg: float, refused: bool) -> None:
    heading = math.radians(turn_deg)  # the second leg's direction; the first runs along +x
    points = [(0.0, 0.0), (10.0, 0.0), (10.0 + 5 * math.cos(heading), 5 * math.sin(heading))]
    if refused:
        with pytest.raises(InputError, match=r"waypoint 2: the path doubles back"):
            clean_waypoints(points)
    else:
        assert clean_waypoints(points).shape == (3, 2)


def test_waypoint_csv_line_numbers_count_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "gaps.csv"
    path.write_text("x,y\n\n0,0\n\n5,0\n5,oops\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"gaps\.csv:6: y is not a number: 'oops'"):
        load_waypoints_csv(path)


@pytest.mark.parametrize("strategy", ["single", "dual"])
@pytest.mark.parametrize("name", sorted(BUILTIN_WAYPOINTS))
def test_the_built_in_paths_pass_every_check(strategy: str, name: str) -> None:
    label, waypoints = checked_waypoints(paper_config(strategy), name)
    assert label == name
    np.testing.assert_array_equal(waypoints, np.array(BUILTIN_WAYPOINTS[name]))


@pytest.mark.parametrize(("radius", "ok"), [(0.2, False), (0.24, False), (0.3, True), (0.5, True)])
def test_a_turn_must_be_wider_than_the_formation_half_width(tmp_path: Path, radius: float, ok: bool) -> None:
    # the square of side 0.5 m has robots 0.25 m either side of the centre line
    path = tmp_path / "arc.csv"
    path.write_bytes(circle_csv(radius))
    settings = paper_config("single")
    if ok:
        label, _ = checked_waypoints(settings, path)
        assert label == "arc"
    else:
        with pytest.raises(InputError, match=r"arc\.csv: the turn near .* half-width 0\.250 m"):
            checked_waypoints(settings, path)


def test_a_narrower_formation_may_take_a_tighter_turn(tmp_path: Path) -> None:
    path = tmp_path / "arc.csv"
    path.write_bytes(circle_csv(0.2))
    settings = paper_config("single")
    narrow = dataclasses.replace(settings, formation=dataclasses.replace(settings.formation, spacing=0.3))
    assert checked_waypoints(narrow, path)[0] == "arc"


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"path": 5}, InputError, r"waypoints: expected an \(n, 2\) array"),
        ({"path": [[0, 0], [np.nan, 1]]}, InputError, r"waypoint 2: coordinates must be finite"),
        ({"path": [[0, 0], [10, 0], [3, 0]]}, InputError, r"waypoint 2: the path doubles back"),
        ({"path": [[0, 0], ["a", 0]]}, InputError, r"waypoints: expected numbers \(m\)"),
        ({"settings": "paper"}, InputError, r"settings: expected formation_mpc Settings"),
        ({"overrides": "mpc.dt=0.1"}, ConfigError, r"overrides: expected a list of 'section\.field=value'"),
        ({"overrides": ["mpc.dt=0"]}, ConfigError,
         r"^mpc\.dt: expected a value in \[0\.0001, 1\] s, got 0\.0$"),
        ({"strategy": "triple"}, ConfigError, r"strategy\.name: expected one of single, dual"),
    ],
)
def test_the_python_api_raises_input_errors(kwargs: dict, error: type, pattern: str) -> None:
    from formation_mpc.api import simulate

    with pytest.raises(error, match=pattern):
        simulate(duration_s=0.1, **kwargs)


def test_a_failed_save_leaves_no_metrics_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The run crashes while writing its folder: no metrics.json (not even an old one), no temp files."""
    from formation_mpc import cli as cli_module
    from formation_mpc.api import simulate
    from formation_mpc.outputs import io as io_module

    result = simulate(path="straight", duration_s=0.2)
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("{}\n", encoding="utf-8")  # from an earlier run
    real = io_module.write_atomic

    def failing(path: Path, text: str) -> None:
        if Path(path).name == "config.toml":
            raise OSError(28, "No space left on device")
        real(path, text)

    monkeypatch.setattr(io_module, "write_atomic", failing)
    with pytest.raises(InputError, match=r"--out: cannot write into .* \(No space left on device\)"):
        cli_module._save_run(result, out)
    assert sorted(p.name for p in out.iterdir()) == ["trajectory.csv"]
