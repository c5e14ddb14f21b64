"""The Python API: build a scenario from settings, simulate it, get a result.

Example
-------
>>> from formation_mpc import simulate
>>> result = simulate(strategy="dual", path="turn")      # doctest: +SKIP
>>> result.metrics["formation_deviation_mean_m"]          # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.qp import BACKEND_NAMES
from formation_mpc.settings.schema import STRATEGY_VARIANTS, Settings, resolve_settings, to_toml
from formation_mpc.sim.metrics import run_metrics
from formation_mpc.sim.simulation import RunLog, Simulation
from formation_mpc.world.obstacles import World, load_world
from formation_mpc.world.scenarios import Scenario, build_scenario, check_run_budget


@dataclass
class RunResult:
    """A finished run.

    Attributes
    ----------
    scenario : Scenario
        What was simulated.
    log : RunLog
        States, inputs, references, predictions, timings.
    metrics : dict
        The ``metrics.json`` mapping.
    backend : str
        Solver backend used.
    """

    scenario: Scenario
    log: RunLog
    metrics: dict[str, Any]
    backend: str

    def save(self, out_dir: str | Path) -> None:
        """Write ``trajectory.csv``, ``metrics.json`` and ``config.toml`` into ``out_dir``."""
        from formation_mpc.outputs.io import write_run

        write_run(Path(out_dir), self.log, self.metrics, to_toml(self.scenario.settings))


def simulate(
    strategy: str | None = None,
    path: str | np.ndarray = "straight",
    settings: Settings | None = None,
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    seed: int | None = None,
    world: str | Path | World | None = None,
) -> RunResult:
    """Simulate one run and compute its metrics.

    Parameters
    ----------
    strategy : str, optional
        ``"single"``, ``"dual"``, ``"hybrid"`` or a variant such as
        ``"dual-full"``; the paper's Table I column of it is the base settings
        (ignored when ``settings`` is given).
    path : str or ndarray
        Built-in path name, waypoint CSV file, or waypoints (n, 2) in m.
    settings : Settings, optional
        Ready settings; otherwise resolved from ``strategy``, ``config_file``
        and ``overrides`` (``["section.field=value", ...]``).
    backend : str
        ``"dense"`` (DAQP, default) or ``"cvxpy"`` (the oracle).
    duration_s : float, optional
        Cap on simulated time (s).
    seed : int, optional
        Seed of the run's random generator (the ``[noise]`` draws).
    world : str, path or World, optional
        A world file (racks, arena) or a ready :class:`World`; the bodies
        must not touch it.
    """
    if backend not in BACKEND_NAMES:
        raise InputError(f"backend: expected one of {', '.join(BACKEND_NAMES)}, got {backend!r}")
    if duration_s is not None and not (
        isinstance(duration_s, (int, float)) and not isinstance(duration_s, bool)
        and math.isfinite(duration_s) and duration_s > 0
    ):
        raise InputError(f"duration_s: expected a positive number of seconds, got {duration_s!r}")
    if seed is not None and not (
        isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and 0 <= seed < 2**63
    ):
        raise InputError(f"seed: expected a whole number from 0 to 2**63 - 1, got {seed!r}")
    if settings is None:
        settings = resolve_settings(
            strategy, Path(config_file) if config_file is not None else None, overrides
        )
    if world is not None and not isinstance(world, World):
        world = load_world(world)
    scenario = build_scenario(settings, path, world=world)
    check_run_budget(settings, scenario.formation.size, duration_s)
    log = Simulation(scenario, backend=backend, duration_s=duration_s, seed=seed).run()
    metrics = run_metrics(log, scenario, backend)
    if strategy in STRATEGY_VARIANTS:
        metrics["strategy"] = strategy
    metrics["seed"] = seed
    return RunResult(scenario, log, metrics, backend)
