"""A grid of strategies and paths run ``N`` times with seeded noise: the rows behind interval tables.

The runs are a sweep (:mod:`formation_mpc.experiments.sweep`): each run's seed
derives from the grid seed, its strategy, its path and its number, so the
rows do not depend on the number of worker processes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from formation_mpc.experiments.sweep import engine, plan_sweep


def run_replicates(
    strategies: list[str],
    paths: list[str],
    runs: int,
    seed: int,
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    workers: int | None = 1,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    preset: str | None = None,
    world: Path | None = None,
) -> list[dict[str, Any]]:
    """``runs`` seeded runs of every strategy on every path; their rows sorted by run.

    Parameters
    ----------
    strategies, paths : list of str
        The grid.
    runs : int
        Runs per strategy and path.
    seed : int
        Grid seed.
    config_file, overrides, backend, duration_s
        As for :func:`formation_mpc.experiments.sweep.plan_sweep`.
    workers : int, optional
        Worker processes (1: this process).
    progress : callable, optional
        ``progress(done, total, row)`` after each run.
    preset : str, optional
        Named configuration the settings start from.
    world : Path, optional
        World file (racks, arena) every run must clear.
    """
    tasks = plan_sweep(
        strategies, paths, runs, seed, config_file, overrides, backend, duration_s, preset=preset, world=world
    )
    rows = []
    with engine("local", workers) as run_all:
        for row in run_all(tasks):
            rows.append(row)
            if progress is not None:
                progress(len(rows), len(tasks), row)
    return sorted(rows, key=lambda r: r["run"])
