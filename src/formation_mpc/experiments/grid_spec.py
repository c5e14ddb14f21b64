"""What a grid of runs is (strategies by paths, and the settings they start from), and its run notes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class GridSpec:
    """Every strategy on every path, from one set of settings.

    Attributes
    ----------
    strategies, paths : tuple of str
        The grid: strategy names; path names or waypoint CSV files.
    seed : int, optional
        Grid seed; every run's seed derives from it, its strategy, path and
        number (:func:`formation_mpc.experiments.sweep.run_seed`). None: each
        run draws its own (a replicated grid needs one).
    config_file : Path, optional
        Settings TOML file over each strategy's defaults (``--config``).
    overrides : tuple of str
        ``key=value`` settings over the file (``--set``).
    backend : str
        QP backend, ``"dense"`` (default) or ``"cvxpy"``.
    duration_s : float, optional
        Cap on every run's simulated time (s); None: ``goal.max_time_s``.
    preset : str, optional
        Named configuration the settings start from; Table I when None.
    world : Path, optional
        World file (racks, arena) every run must clear (``--world``).
    """

    strategies: tuple[str, ...]
    paths: tuple[str, ...]
    seed: int | None = None
    config_file: Path | None = None
    overrides: tuple[str, ...] = ()
    backend: str = "dense"
    duration_s: float | None = None
    preset: str | None = None
    world: Path | None = None


def settings_notes(grid: GridSpec) -> list[str]:
    """The report lines that say where the runs' settings and world came from, one a source given."""
    notes = []
    if grid.overrides:
        changed = ", ".join(f"`{o}`" for o in grid.overrides)
        notes.append(f"Settings changed from the paper's: {changed}.")
    if grid.config_file is not None:
        notes.append(f"Settings read from `{grid.config_file}`.")
    if grid.preset is not None:
        notes.append(f"Settings of preset `{grid.preset}` (`formation-mpc presets`).")
    if grid.world is not None:
        notes.append(f"Racks and arena read from `{grid.world}`.")
    return notes
