"""Figures: the plotted data are the simulated data, with labels, legends and sizes as promised.

The truths are the run's own log (states, references) and distances computed
here with ``numpy.hypot``, never the plotting module's helpers.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from formation_mpc import simulate
from formation_mpc.errors import InputError
from formation_mpc.outputs.plots import (
    grid_figure,
    payload_outline,
    require_matplotlib,
    run_figure,
    save_figure,
    snapshot_indices,
)


@pytest.fixture(scope="module")
def turn_run():
    return simulate(strategy="single", path="turn", duration_s=1.5)


@pytest.fixture(scope="module")
def grid_runs():
    return [simulate(strategy="dual", path=p, duration_s=1.0) for p in ("straight", "turn", "curved")]


def lines_by_gid(ax) -> dict[str, object]:
    return {line.get_gid(): line for line in ax.get_lines() if line.get_gid()}




def test_tracking_panel_plots_the_simulated_paths(turn_run):
    log, scenario = turn_run.log, turn_run.scenario
    fig = run_figure(scenario, log, turn_run.metrics)
    tracking = fig.axes[0]
    lines = lines_by_gid(tracking)
    n = log.states.shape[1]
    assert n == 4
    for i in range(n):
        path = lines[f"robot-{i}-path"]
        np.testing.assert_array_equal(path.get_xdata(), log.states[:, i, 0])
        np.testing.assert_array_equal(path.get_ydata(), log.states[:, i, 1])
        offset = lines[f"robot-{i}-offset-path"]
        np.testing.assert_array_equal(offset.get_xdata(), scenario.tracks[i].path.x)
        np.testing.assert_array_equal(offset.get_ydata(), scenario.tracks[i].path.y)
    np.testing.assert_array_equal(lines["centerline"].get_xdata(), scenario.centerline.x)
    # the first snapshot is the formation at t = 0: the polygon's corners are the robots' start positions
    snapshot = next(p for p in tracking.patches if p.get_gid() == "snapshot-0")
    corners = snapshot.get_xy()[:4]
    assert {tuple(np.round(c, 9)) for c in corners} == {tuple(np.round(p, 9)) for p in log.states[0, :, :2]}
    assert tracking.get_aspect() == 1.0
    assert tracking.get_xlabel() == "x (m)" and tracking.get_ylabel() == "y (m)"
    assert tracking.get_legend() is not None


def test_speed_panel_plots_speeds_and_reference_speeds(turn_run):
    log = turn_run.log
    speeds = run_figure(turn_run.scenario, log).axes[1]
    lines = lines_by_gid(speeds)
    for i in range(log.states.shape[1]):
        line = lines[f"robot-{i}-speed"]
        np.testing.assert_array_equal(line.get_xdata(), log.t)
        np.testing.assert_array_equal(line.get_ydata(), log.states[:, i, 3])
        ref = lines[f"robot-{i}-reference-speed"]
        np.testing.assert_array_equal(ref.get_xdata(), log.t[: log.steps])
        np.testing.assert_array_equal(ref.get_ydata(), log.references[:, i, 3])
    assert "(m/s)" in speeds.get_ylabel() and "(s)" in speeds.get_xlabel()
    # the run accelerated from rest: the plotted speed really changes
    assert np.ptp(lines["robot-0-speed"].get_ydata()) > 0.5


def test_formation_panel_plots_pair_distances_against_the_target(turn_run):
    log, scenario = turn_run.log, turn_run.scenario
    formation_ax = run_figure(scenario, log).axes[2]
    lines = lines_by_gid(formation_ax)
    xy = log.states[:, :, :2]
    pairs = scenario.formation.side_pairs
    assert len(pairs) == 4
    for i, j in pairs:
        line = lines[f"pair-{i}-{j}-distance"]
        expected = np.hypot(xy[:, i, 0] - xy[:, j, 0], xy[:, i, 1] - xy[:, j, 1])
        np.testing.assert_allclose(line.get_ydata(), expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(line.get_xdata(), log.t)
    spacing = scenario.settings.formation.spacing
    target = lines[f"target-{spacing:.3f}"]
    np.testing.assert_allclose(target.get_ydata(), [spacing, spacing])
    low, high = formation_ax.get_ylim()
    assert low <= spacing - 0.1 and high >= spacing + 0.1
    assert formation_ax.get_ylabel() == "pair distance (m)"


def test_run_figure_png_is_wide_enough(turn_run, tmp_path):
    path = save_figure(run_figure(turn_run.scenario, turn_run.log, turn_run.metrics), tmp_path / "figure.png")
    with Image.open(path) as image:
        width, height = image.size
        assert width >= 1200
        # not a blank canvas: many colours are drawn
        assert len(image.convert("RGB").getcolors(maxcolors=1 << 20)) > 50
    assert not list(tmp_path.glob(".*tmp"))


def test_grid_figure_has_a_row_per_path_with_that_runs_data(grid_runs, tmp_path):
    fig = grid_figure([(r.scenario, r.log) for r in grid_runs], title="Dual leader")
    axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(axes) == 9
    for row, r in enumerate(grid_runs):
        tracking, speeds, formation_ax = axes[3 * row: 3 * row + 3]
        assert r.scenario.name in tracking.get_title(loc="left")
        path_x = lines_by_gid(tracking)["robot-2-path"].get_xdata()
        np.testing.assert_array_equal(path_x, r.log.states[:, 2, 0])
        speed = lines_by_gid(speeds)["robot-1-speed"].get_ydata()
        np.testing.assert_array_equal(speed, r.log.states[:, 1, 3])
        assert "pair-0-1-distance" in lines_by_gid(formation_ax)
    path = save_figure(fig, tmp_path / "grid.png")
    with Image.open(path) as image:
        assert image.size[0] >= 1200


def test_payload_outline_walks_around_the_square(turn_run):
    formation = turn_run.scenario.formation
    order = payload_outline(formation)
    assert sorted(order.tolist()) == [0, 1, 2, 3]
    xy = formation.offsets[order]
    shoelace = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    spacing = turn_run.scenario.settings.formation.spacing
    # a simple counter-clockwise polygon through the corners has the square's full area
    assert shoelace == pytest.approx(spacing**2)


def test_snapshot_indices_every_two_seconds_and_the_end():
    t = np.arange(101) * 0.05  # 0 .. 5 s
    np.testing.assert_allclose(t[snapshot_indices(t, 2.0)], [0.0, 2.0, 4.0, 5.0])
    with pytest.raises(InputError):
        snapshot_indices(t, 0.0)


def test_missing_matplotlib_is_an_input_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(InputError, match=r"formation-mpc\[plot\]"):
        require_matplotlib()


def test_cli_plot_needs_out(cli):
    code, out, err = cli("run", "--plot", "--duration", "0.5")
    assert code == 2
    assert err.startswith("error: --plot") and "--out" in err
    assert "Traceback" not in err


def test_cli_run_plot_writes_the_figure(cli, tmp_path):
    out = tmp_path / "run"
    code, _, err = cli(
        "run", "--strategy", "dual", "--path", "curved", "--duration", "1", "--plot",
        "--out", str(out),
    )
    assert code == 0, err
    with Image.open(out / "figure.png") as image:
        assert image.size[0] >= 1200
    assert (out / "metrics.json").exists()
