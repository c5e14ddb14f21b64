"""A grid of strategies and paths run ``N`` times with seeded noise: the rows behind interval tables.

The runs are a sweep (:mod:`formation_mpc.experiments.sweep`): each run's seed
derives from the grid seed, its strategy, its path and its number, so the
rows do not depend on the number of worker processes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from formation_mpc.experiments.grid_spec import GridSpec
from formation_mpc.experiments.sweep import engine, plan_sweep


def run_replicates(
    grid: GridSpec,
    runs: int,
    workers: int | None = 1,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """``runs`` seeded runs of every strategy on every path; their rows sorted by run.

    Parameters
    ----------
    grid : GridSpec
        The strategies, paths, grid seed and settings, as for
        :func:`formation_mpc.experiments.sweep.plan_sweep` (``grid.seed``
        must be given).
    runs : int
        Runs per strategy and path.
    workers : int, optional
        Worker processes (1: this process).
    progress : callable, optional
        ``progress(done, total, row)`` after each run.
    """
    tasks = plan_sweep(
        list(grid.strategies), list(grid.paths), runs, grid.seed, grid.config_file, list(grid.overrides),
        grid.backend, grid.duration_s, preset=grid.preset, world=grid.world,
    )
    rows = []
    with engine("local", workers) as run_all:
        for row in run_all(tasks):
            rows.append(row)
            if progress is not None:
                progress(len(rows), len(tasks), row)
    return sorted(rows, key=lambda r: r["run"])
