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

from formation_mpc.outputs.report import (
    PAPER_PATH_ORDER,
    PAPER_STRATEGIES,
    STRATEGY_NAMES,
    Finding,
    ReproductionFiles,
    paper_findings,
    report_markdown,
)


def reproduce(
    out_dir: str | Path,
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    plot: bool = True,
    animate: bool = True,
    frame_dt_s: float = 0.1,
    strategies: Sequence[str] = PAPER_STRATEGIES,
    paths: Sequence[str] = PAPER_PATH_ORDER,
    echo: Callable[[str], None] | None = None,
    seed: int | None = None,
    preset: str | None = None,
    beside: Sequence[str] = (),
) -> tuple[str, list[Any], list[Finding]]:
    """Run the paper's grid and write the report with its figures and animations.

    Parameters
    ----------
    out_dir : str or Path
        Output folder; ``report.md`` is written last.
    config_file, overrides, backend, duration_s
        As for :func:`formation_mpc.experiments.compare.run_grid`.
    plot : bool
        Write each run's ``figure.png`` and the grid figures ``fig_<strategy>.png``.
    animate : bool
        Write each run's ``animation.gif``.
    frame_dt_s : float
        Simulated time between animation frames (s).
    strategies, paths : sequence of str
        The grid (the paper's by default).
    echo : callable, optional
        Receives one progress line per finished run, figure and animation.
    seed : int, optional
        Seed of the grid, as for :func:`~formation_mpc.experiments.compare.run_grid`.
    preset : str, optional
        Base settings of the runs (a preset name, e.g. ``"paper-scripts"``);
        Table I when omitted.
    beside : sequence of str
        Further sets of runs for the side-by-side section, metrics only (no
        folders, figures or animations): preset names, or ``"default"`` for
        the paper's equations (Table I). They get ``duration_s`` but not
        ``config_file`` or ``overrides``.

    Returns
    -------
    (str, list of RunResult, list of Finding)
        The report's Markdown, the runs, and the checked findings.
    """
    from formation_mpc.experiments.compare import run_grid, write_comparison
    from formation_mpc.outputs.io import write_atomic

    say = echo or (lambda _line: None)
    out = Path(out_dir)
    if plot or animate:
        from formation_mpc.outputs.plots import require_matplotlib

        require_matplotlib()
    if animate:
        from formation_mpc.outputs.animation import frame_stride

        frame_stride(1.0, frame_dt_s)  # validate before simulating
    start = time.perf_counter()
    total = len(strategies) * len(paths)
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

    results = run_grid(
        list(strategies), list(paths), config_file=config_file, overrides=overrides, backend=backend,
        duration_s=duration_s, progress=on_run, seed=seed, preset=preset,
    )
    columns = []
    for label in beside:
        say(f"runs of {label} for the side-by-side columns")
        runs = run_grid(
            list(strategies), list(paths), backend=backend, duration_s=duration_s,
            preset=None if label == "default" else label, seed=seed,
        )
        columns.append((label, [r.metrics for r in runs]))
    write_comparison(results, out)
    files = ReproductionFiles()
    for r in results:
        key = (r.metrics["strategy"], r.metrics["path"])
        files.run_dirs[key] = f"{key[0]}_{key[1]}"
    if plot:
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
            save_figure(grid_figure(runs, title=f"{name}: trajectory tracking, speed profiles, formation"),
                        out / rel)
            files.grid_figures[strategy] = rel
            say(f"figure {rel}")
    if animate:
        from formation_mpc.outputs.animation import write_animation

        for n, r in enumerate(results, start=1):
            key = (r.metrics["strategy"], r.metrics["path"])
            rel = f"{files.run_dirs[key]}/animation.gif"
            t0 = time.perf_counter()
            frames = write_animation(r.scenario, r.log, out / rel, frame_dt_s=frame_dt_s)
            files.animations[key] = rel
            say(f"[{n}/{total}] animation {rel}: {frames} frames ({time.perf_counter() - t0:.1f} s)")
    notes = []
    if duration_s is not None:
        notes.append(f"Every run was capped at {duration_s:g} s of simulated time (`--duration`).")
    if overrides:
        notes.append("Settings changed from the paper's: " + ", ".join(f"`{o}`" for o in overrides) + ".")
    if config_file is not None:
        notes.append(f"Settings read from `{config_file}`.")
    if preset is not None:
        notes.append(f"Settings of preset `{preset}` (`formation-mpc presets`).")
    markdown = report_markdown(
        [r.metrics for r in results], files, wall_time_s=time.perf_counter() - start, notes=notes,
        columns=columns, title=preset or "default",
    )
    write_atomic(out / "report.md", markdown)
    say(f"wrote {out / 'report.md'}")
    return markdown, results, paper_findings([r.metrics for r in results])
