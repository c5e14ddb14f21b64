"""The Python API: build a scenario from settings, simulate it, get a result.

Example
-------
>>> from formation_mpc import simulate
>>> result = simulate(strategy="dual", path="turn")      # doctest: +SKIP
>>> result.metrics["formation_deviation_mean_m"]          # doctest: +SKIP
"""

from __future__ import annotations

import inspect
import math
import secrets
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.qp import BACKEND_NAMES
from formation_mpc.settings.schema import STRATEGY_VARIANTS, Settings, resolve_settings, to_toml, validate
from formation_mpc.sim.metrics import run_metrics
from formation_mpc.sim.run_budget import check_run_budget
from formation_mpc.sim.simulation import RunLog, Simulation
from formation_mpc.world.obstacles import World, load_world
from formation_mpc.world.scenarios import Scenario, build_scenario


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
        """Write ``trajectory.csv``, ``config.toml``, ``log.npz`` and ``metrics.json`` into ``out_dir``.

        The folder then holds all that :meth:`load`, ``formation-mpc plot``,
        ``view``, ``animate`` and ``export`` need (see
        :mod:`formation_mpc.outputs.run_archive`).
        """
        from formation_mpc.outputs.io import write_run
        from formation_mpc.outputs.run_archive import archive_bytes

        write_run(
            Path(out_dir), self.log, self.metrics, to_toml(self.scenario.settings),
            archive=archive_bytes(self.scenario, self.log),
        )

    @classmethod
    def load(cls, run_dir: str | Path) -> RunResult:
        """Read a run folder written by :meth:`save` (or ``formation-mpc run --out``) back.

        Raises
        ------
        InputError
            When a file of the folder is missing or unreadable.
        """
        from formation_mpc.outputs.run_archive import read_run_folder

        scenario, log, metrics = read_run_folder(run_dir)
        return cls(scenario, log, metrics, str(metrics.get("backend", "dense")))

    def __repr__(self) -> str:
        m = self.metrics
        ttg = m.get("time_to_goal_s")
        dev = m.get("formation_deviation_mean_m")
        return (
            f"RunResult(strategy={m.get('strategy')!r}, path={m.get('path')!r}, "
            f"robots={self.log.states.shape[1]}, outcome={m.get('outcome')!r}, "
            f"time_to_goal_s={ttg if ttg is None else round(ttg, 3)}, steps={self.log.steps}, "
            f"formation_deviation_mean_m={dev if dev is None else round(dev, 4)}, "
            f"seed={m.get('seed')}, backend={self.backend!r})"
        )

    def plot(self, path: str | Path | None = None) -> Any:
        """The run's figure (tracking, speeds, formation) as ``formation-mpc run --plot`` draws it.

        Needs matplotlib. Returns the :class:`matplotlib.figure.Figure`; with
        ``path``, also writes it there (PNG).
        """
        from formation_mpc.outputs.plots import require_matplotlib, run_figure, save_figure

        require_matplotlib()
        fig = run_figure(self.scenario, self.log, self.metrics)
        if path is not None:
            save_figure(fig, path)
        return fig

    def to_pandas(self) -> Any:
        """The run as a long :class:`pandas.DataFrame`: one row per robot per recorded state.

        Columns ``t`` (s), ``robot``, ``x``, ``y`` (m), ``theta`` (rad), ``v``
        (m/s), the input applied from that state ``a`` (m/s^2), ``omega``
        (rad/s) and the first reference ``ref_x``, ``ref_y`` (m), ``ref_v``
        (m/s); the final state's input and reference are NaN. Needs pandas
        (``pip install pandas``).
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                'RunResult.to_pandas needs pandas: pip install pandas (or "formation-mpc[all]")'
            ) from None
        log = self.log
        steps, n = log.steps, log.states.shape[1]
        pad = np.full((1, n, 2), np.nan)
        inputs = np.concatenate([log.inputs, pad])
        refs = np.concatenate([log.references[:, :, [0, 1, 3]], np.full((1, n, 3), np.nan)])
        columns = {
            "t": np.repeat(log.t[: steps + 1], n),
            "robot": np.tile(np.arange(n), steps + 1),
            **{name: log.states[:, :, c].ravel() for c, name in enumerate(("x", "y", "theta", "v"))},
            "a": inputs[:, :, 0].ravel(),
            "omega": inputs[:, :, 1].ravel(),
            **{name: refs[:, :, c].ravel() for c, name in enumerate(("ref_x", "ref_y", "ref_v"))},
        }
        return pd.DataFrame(columns)


def simulate(
    strategy: str | None = None,
    path: str | np.ndarray = "straight",
    settings: Settings | None = None,
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    seed: int | None = None,
    progress: Callable[[float, float], None] | None = None,
    preset: str | None = None,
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
        Seed of the run's random generator (the ``[noise]`` draws); default
        ``settings.noise.seed``, or a fresh one drawn when that is -1. The
        seed used is in ``metrics["seed"]`` and the saved ``config.toml``.
    preset : str, optional
        A preset name (:mod:`formation_mpc.settings.presets`) as the base
        settings instead of Table I (ignored when ``settings`` is given).
    world : str, path or World, optional
        A world file (racks, arena) or a ready :class:`World`; the bodies
        must not touch it.
    progress : callable, optional
        Called as ``progress(t_s, max_time_s)`` after every control step:
        simulated time so far and the most the run may take (s).
    """
    inputs = dict(locals())  # the parameters, read before any other name is bound
    del inputs["progress"]
    sim = _prepare(inputs)
    if progress is None:
        log = sim.run()
    else:
        while not sim.done:
            sim.step()
            progress(sim.t, sim.max_time_s)
        log = sim.log()
    return run_result(sim, log, strategy)


_PREPARE_SIGNATURE = inspect.signature(simulate).replace(
    parameters=[p for name, p in inspect.signature(simulate).parameters.items() if name != "progress"],
    return_annotation="Simulation",
)


def prepare_simulation(*args: Any, **kwargs: Any) -> Simulation:
    """The first part of :func:`simulate` (its parameters but ``progress``): checked inputs, settings,
    scenario, a ready :class:`Simulation`, whose scenario's ``settings.noise.seed`` is the seed of the run.

    With :func:`run_result` after ``Simulation.run``, this is :func:`simulate`
    without a progress callback; apart, the two time the fixed cost of a run
    (``formation-mpc bench``).
    """
    bound = _PREPARE_SIGNATURE.bind(*args, **kwargs)
    bound.apply_defaults()
    return _prepare(bound.arguments)


prepare_simulation.__signature__ = _PREPARE_SIGNATURE


def _prepare(inputs: dict[str, Any]) -> Simulation:
    """:func:`prepare_simulation` of the parameters of :func:`simulate` but ``progress``, by name."""
    run = SimpleNamespace(**inputs)
    if run.backend not in BACKEND_NAMES:
        raise InputError(f"backend: expected one of {', '.join(BACKEND_NAMES)}, got {run.backend!r}")
    duration_s = run.duration_s
    if duration_s is not None and not (
        isinstance(duration_s, (int, float)) and not isinstance(duration_s, bool)
        and math.isfinite(duration_s) and duration_s > 0
    ):
        raise InputError(f"duration_s: expected a positive number of seconds, got {duration_s!r}")
    if run.seed is not None and not (
        isinstance(run.seed, (int, np.integer)) and not isinstance(run.seed, bool) and 0 <= run.seed < 2**63
    ):
        raise InputError(f"seed: expected a whole number from 0 to 2**63 - 1, got {run.seed!r}")
    settings = run.settings
    resolved = settings is None  # resolve_settings validates its result, settings given are checked below
    if resolved:
        config_file = Path(run.config_file) if run.config_file is not None else None
        settings = resolve_settings(run.strategy, config_file, run.overrides, preset=run.preset)
    if not isinstance(settings, Settings):
        raise InputError(f"settings: expected formation_mpc Settings, got {type(settings).__name__}")
    seed = resolve_seed(run.seed, settings)
    settings = replace(settings, noise=replace(settings.noise, seed=seed))
    world = run.world
    if world is not None and not isinstance(world, World):
        world = load_world(world)
    if not resolved:
        validate(settings)
    # the seed set is one resolve_seed admits, 0 to 2**63 - 1, within the range of noise.seed
    scenario = build_scenario(settings, run.path, world=world, settings_checked=True)
    check_run_budget(settings, scenario.formation.size, duration_s)
    return Simulation(scenario, backend=run.backend, duration_s=duration_s, seed=seed)


def run_result(sim: Simulation, log: RunLog, strategy: str | None = None) -> RunResult:
    """The last part of :func:`simulate`: the metrics of the finished ``sim`` and its ``log``, as a result.

    ``strategy`` is the one asked of :func:`prepare_simulation` (a variant
    such as ``"dual-full"`` names the run's strategy in the metrics).
    """
    metrics = run_metrics(log, sim.scenario, sim.backend_name)
    if strategy in STRATEGY_VARIANTS:
        metrics["strategy"] = strategy
    metrics["seed"] = sim.scenario.settings.noise.seed
    return RunResult(sim.scenario, log, metrics, sim.backend_name)


def draw_seed() -> int:
    """A fresh seed from the operating system's entropy, 0 to 2**32 - 1."""
    return secrets.randbits(32)


def resolve_seed(seed: int | None, settings: Settings) -> int:
    """The seed a run uses: ``seed`` if given, else ``settings.noise.seed`` if set (>= 0), else drawn.

    Raises
    ------
    InputError
        For a seed that is not a whole number from 0 to 2**63 - 1.
    """
    if seed is None:
        return settings.noise.seed if settings.noise.seed >= 0 else draw_seed()
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise InputError(f"seed: expected a whole number from 0 to 2**63 - 1, got {seed!r}")
    return int(seed)
