"""The one-command reproduction: the paper's grid, its tables beside ours, its findings checked.

:func:`reproduce` runs both strategies on the three paths, writes one folder
per run (as ``run --out`` does), ``summary.csv``, ``comparison.md``, the
per-run figures and animations, the two grid figures (the paper's Figs. 2
and 3) and, last, ``report.md`` (:mod:`formation_mpc.outputs.report`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from formation_mpc.experiments.grid_spec import GridSpec, settings_notes
from formation_mpc.outputs.report import (
    PAPER_PATH_ORDER,
    PAPER_STRATEGIES,
    STRATEGY_NAMES,
    Finding,
    ReproductionFiles,
    paper_findings,
    report_markdown,
)

PAPER_GRID = GridSpec(strategies=PAPER_STRATEGIES, paths=PAPER_PATH_ORDER)
"""The paper's grid: both strategies on the three paths, Table I, seeds drawn."""


def reproduce(
    out_dir: str | Path,
    grid: GridSpec = PAPER_GRID,
    plot: bool = True,
    animate: bool = True,
    frame_dt_s: float = 0.1,
    echo: Callable[[str], None] | None = None,
    beside: Sequence[str] = (),
) -> tuple[str, list[Any], list[Finding]]:
    """Run the paper's grid and write the report with its figures and animations.

    Parameters
    ----------
    out_dir : str or Path
        Output folder; ``report.md`` is written last.
    grid : GridSpec
        Strategies, paths, seed and settings of the runs, as for
        :func:`formation_mpc.experiments.compare.run_grid` (the paper's grid
        by default; ``grid.preset`` None is Table I, ``grid.world`` must be
        None).
    plot : bool
        Write each run's ``figure.png`` and the grid figures ``fig_<strategy>.png``.
    animate : bool
        Write each run's ``animation.gif``.
    frame_dt_s : float
        Simulated time between animation frames (s).
    echo : callable, optional
        Receives one progress line per finished run, figure and animation.
    beside : sequence of str
        Further sets of runs for the side-by-side section, metrics only (no
        folders, figures or animations): preset names, or ``"default"`` for
        the paper's equations (Table I). They get ``grid.duration_s`` but not
        ``grid.config_file`` or ``grid.overrides``.

    Returns
    -------
    (str, list of RunResult, list of Finding)
        The report's Markdown, the runs, and the checked findings.
    """
    from formation_mpc.experiments.compare import run_grid, write_comparison
    from formation_mpc.outputs.io import write_atomic

    say = echo or (lambda _line: None)
    out = Path(out_dir)
    _check_outputs(plot, animate, frame_dt_s)
    start = time.perf_counter()
    total = len(grid.strategies) * len(grid.paths)
    results = run_grid(
        list(grid.strategies), list(grid.paths), config_file=grid.config_file, overrides=list(grid.overrides),
        backend=grid.backend, duration_s=grid.duration_s, progress=_run_lines(total, say), seed=grid.seed,
        preset=grid.preset,
    )
    columns = _beside_columns(grid, beside, say)
    write_comparison(results, out)
    files = ReproductionFiles()
    for r in results:
        key = (r.metrics["strategy"], r.metrics["path"])
        files.run_dirs[key] = f"{key[0]}_{key[1]}"
    if plot:
        _write_figures(results, grid.strategies, out, files, say)
    if animate:
        _write_animations(results, out, files, frame_dt_s, say)
    notes = []
    if grid.duration_s is not None:
        notes.append(f"Every run was capped at {grid.duration_s:g} s of simulated time (`--duration`).")
    markdown = report_markdown(
        [r.metrics for r in results], files, wall_time_s=time.perf_counter() - start,
        notes=notes + settings_notes(grid), columns=columns, title=grid.preset or "default",
    )
    write_atomic(out / "report.md", markdown)
    say(f"wrote {out / 'report.md'}")
    return markdown, results, paper_findings([r.metrics for r in results])


def _check_outputs(plot: bool, animate: bool, frame_dt_s: float) -> None:
    """Refuse before any run what the figures or animations would fail on: no matplotlib, a bad frame step."""
    if plot or animate:
        from formation_mpc.outputs.plots import require_matplotlib

        require_matplotlib()
    if animate:
        from formation_mpc.outputs.animation import frame_stride

        frame_stride(1.0, frame_dt_s)


def _run_lines(total: int, say: Callable[[str], None]) -> Callable[[dict[str, Any]], None]:
    """The progress callback of the grid: one line per finished run, ``[k/total]`` and its outcome."""
    done = [0]

    def on_run(m: dict[str, Any]) -> None:
        done[0] += 1
        ttg = m.get("time_to_goal_s")
        reached = f"goal in {ttg:.2f} s" if ttg is not None else m.get("outcome", "")
        if ttg is None and m.get("goal_reached_s") is not None:  # went on through a contact
            reached += f" (goal reached in {m['goal_reached_s']:.2f} s after bodies touched)"
        say(
            f"[{done[0]}/{total}] {m['strategy']} {m['path']}: {reached}, deviation mean "
            f"{m['formation_deviation_mean_m']:.4f} m, max {m['formation_deviation_max_m']:.4f} m "
            f"({m['wall_time_s']:.1f} s)"
        )

    return on_run


def _beside_columns(
    grid: GridSpec, beside: Sequence[str], say: Callable[[str], None]
) -> list[tuple[str, list[dict[str, Any]]]]:
    """The metrics of each further set of runs for the side-by-side section, labelled."""
    from formation_mpc.experiments.compare import run_grid

    columns = []
    for label in beside:
        say(f"runs of {label} for the side-by-side columns")
        runs = run_grid(
            list(grid.strategies), list(grid.paths), backend=grid.backend, duration_s=grid.duration_s,
            preset=None if label == "default" else label, seed=grid.seed,
        )
        columns.append((label, [r.metrics for r in runs]))
    return columns


def _write_figures(
    results: list[Any], strategies: Sequence[str], out: Path, files: ReproductionFiles,
    say: Callable[[str], None],
) -> None:
    """Each run's ``figure.png`` and each strategy's grid figure; their names recorded in ``files``."""
    from formation_mpc.outputs.plots import grid_figure, run_figure, save_figure

    for r in results:
        key = (r.metrics["strategy"], r.metrics["path"])
        rel = f"{files.run_dirs[key]}/figure.png"
        save_figure(run_figure(r.scenario, r.log, r.metrics), out / rel)
        files.run_figures[key] = rel
    for strategy in strategies:
        runs = [(r.scenario, r.log) for r in results if r.metrics["strategy"] == strategy]
        name = STRATEGY_NAMES.get(strategy, strategy)
        rel = f"fig_{strategy}.png"
        title = f"{name}: trajectory tracking, speed profiles, formation"
        save_figure(grid_figure(runs, title=title), out / rel)
        files.grid_figures[strategy] = rel
        say(f"figure {rel}")


def _write_animations(
    results: list[Any], out: Path, files: ReproductionFiles, frame_dt_s: float, say: Callable[[str], None]
) -> None:
    """Each run's ``animation.gif``, a line per animation; their names recorded in ``files``."""
    from formation_mpc.outputs.animation import write_animation

    for n, r in enumerate(results, start=1):
        key = (r.metrics["strategy"], r.metrics["path"])
        rel = f"{files.run_dirs[key]}/animation.gif"
        t0 = time.perf_counter()
        frames = write_animation(r.scenario, r.log, out / rel, frame_dt_s=frame_dt_s)
        files.animations[key] = rel
        say(f"[{n}/{len(results)}] animation {rel}: {frames} frames ({time.perf_counter() - t0:.1f} s)")
