"""The ``formation-mpc`` command line: a thin layer over the library.

Heavy modules (numpy, scipy, the solvers, matplotlib) are imported inside the
commands, so ``formation-mpc --help`` starts quickly.
"""

from __future__ import annotations

import math
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from formation_mpc.errors import InputError, did_you_mean
from formation_mpc.experiments.grid_spec import GridSpec

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Simulate, compare and benchmark decentralized MPC of robot teams carrying a payload in formation.",
)

StrategyOpt = Annotated[
    str | None,
    typer.Option(
        "--strategy", help="single, dual, hybrid or dual-full (default: the config's, else single)."
    ),
]
FormationOpt = Annotated[
    str | None,
    typer.Option("--formation", help="square (default), grid:RxC:SPACING, or a TOML file of offsets."),
]
PathOpt = Annotated[
    str,
    typer.Option("--path", help="straight, turn, curved, composite, or a waypoint CSV file (header x,y)."),
]
ConfigOpt = Annotated[
    Path | None, typer.Option("--config", help="TOML file with some or all settings.")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one setting, e.g. --set mpc.horizon=10 (repeatable)."),
]
BackendOpt = Annotated[str, typer.Option("--backend", help="dense (DAQP, default) or cvxpy (oracle).")]
WorldOpt = Annotated[
    Path | None,
    typer.Option("--world", help="TOML file of racks and the arena's bounds that the bodies must not touch."),
]
DurationOpt = Annotated[
    float | None, typer.Option("--duration", help="Cap on simulated time (s).")
]
RunsOpt = Annotated[
    int,
    typer.Option("--runs", help="Seeded runs per cell; above 1 also OUT/intervals.md, findings judged."),
]
NoisePositionOpt = Annotated[
    float | None, typer.Option("--noise-position", help="Measurement noise of x and y (m).")
]
NoiseHeadingOpt = Annotated[
    float | None, typer.Option("--noise-heading", help="Heading measurement noise (rad).")
]
NoiseActuationOpt = Annotated[
    float | None, typer.Option("--noise-actuation", help="Noise on each applied input (m/s^2, rad/s).")
]
PresetOpt = Annotated[
    str | None,
    typer.Option("--preset", help="Start from a named configuration (see formation-mpc presets)."),
]


def _preset_strategies(preset: str | None, strategies: str | None, default: str | None) -> str | None:
    """``--strategies`` as given, else the preset's strategies, else ``default``."""
    if preset is not None:
        from formation_mpc.settings.presets import preset_strategies

        found = preset_strategies(preset)  # an unknown name fails here, before any run
        if strategies is None:
            return ",".join(found)
    return strategies if strategies is not None else default


def _with_formation(overrides: list[str] | None, formation: str | None) -> list[str]:
    """``--set`` overrides plus ``formation.shape`` from ``--formation``."""
    items = _overrides(overrides)
    if formation is not None:
        import json

        items.append(f"formation.shape={json.dumps(formation)}")
    return items


def _overrides(items: list[str] | None) -> list[str]:
    """``--set`` items as a list whose errors name ``--set``."""
    from formation_mpc.settings.schema import CommandLineOverrides

    return CommandLineOverrides(items or [])


def _check_backend(name: str) -> str:
    from formation_mpc.qp import BACKEND_NAMES

    if name not in BACKEND_NAMES:
        raise InputError(
            f"--backend: expected one of {', '.join(BACKEND_NAMES)}, got {name!r}"
            + did_you_mean(name, BACKEND_NAMES)
        )
    if name == "cvxpy":
        try:
            import cvxpy  # noqa: F401
        except ImportError:
            raise InputError(
                '--backend cvxpy needs the oracle extra: pip install "formation-mpc[oracle]"'
            ) from None
    return name


def _check_duration(duration: float | None) -> float | None:
    if duration is not None and (not math.isfinite(duration) or duration <= 0):
        raise InputError(f"--duration: expected a positive number of seconds, got {duration}")
    return duration


def _check_out(out: Path | None, option: str = "--out") -> Path | None:
    """``out`` if it is a folder, or can be made one, that this process may write into."""
    if out is None:
        return None
    if not str(out).strip():
        raise InputError(f"{option}: expected a folder name, got {str(out)!r}")
    if out.exists() and not out.is_dir():
        raise InputError(f"{option}: {out} exists and is not a folder")
    existing = out
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(f"{option}: cannot make the folder {out}: {existing} is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{option}: cannot write into {existing} (permission denied)")
    return out


def _check_seed(seed: int | None, option: str = "--seed") -> int | None:
    if seed is not None and not 0 <= seed < 2**63:
        raise InputError(f"{option}: expected a whole number from 0 to 2**63 - 1, got {seed}")
    return seed


def _save_run(result: object, out: Path) -> None:
    """Write a run's folder; ``metrics.json`` exists afterwards only if everything was written."""
    try:
        # a stale metrics.json must not vouch for the files this run is about to replace
        (out / "metrics.json").unlink(missing_ok=True)
        result.save(out)  # type: ignore[attr-defined]
    except OSError as exc:
        raise InputError(f"--out: cannot write into {out} ({exc.strerror or exc})") from None


def _split(value: str, option: str, allowed: tuple[str, ...] | None) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise InputError(f"{option}: expected a comma-separated list, got {value!r}")
    repeated = sorted({i for i in items if items.count(i) > 1})
    if repeated:
        raise InputError(f"{option}: {', '.join(repeated)} listed twice")
    if allowed is not None:
        for item in items:
            if item not in allowed:
                raise InputError(
                    f"{option}: unknown {item!r}; expected some of {', '.join(allowed)}"
                    + did_you_mean(item, allowed)
                )
    return items


def _short(metrics: dict) -> str:
    ttg = metrics["time_to_goal_s"]
    reached = f"goal in {ttg:.2f} s" if ttg is not None else metrics["outcome"]
    return (
        f"{metrics['strategy']:>6} {metrics['path']:<10} {reached:<16} "
        f"deviation mean {metrics['formation_deviation_mean_m']:.4f} m, "
        f"max {metrics['formation_deviation_max_m']:.4f} m; "
        f"{metrics['realtime_factor']:.1f}x real time"
    )


def _check_outputs(
    out: Path | None, plot: bool, animate: bool, animation_format: str, export: str | None
) -> list[str]:
    """Validate ``--plot``, ``--animate``, ``--animation-format`` and ``--export`` before simulating."""
    exports = _split(export, "--export", ("mcap",)) if export is not None else []
    for flag, wanted in (("--plot", plot), ("--animate", animate), ("--export", bool(exports))):
        if wanted and out is None:
            raise InputError(f"{flag}: needs --out DIR to write into")
    if animation_format not in ("gif", "mp4"):
        raise InputError(
            f"--animation-format: expected gif or mp4, got {animation_format!r}"
            + did_you_mean(animation_format, ("gif", "mp4"))
        )
    if plot or animate:
        from formation_mpc.outputs.plots import require_matplotlib

        require_matplotlib()
    if animate and animation_format == "mp4":
        from formation_mpc.outputs.animation import ffmpeg_executable

        if ffmpeg_executable() is None:
            raise InputError("--animation-format mp4: needs ffmpeg (or pip install imageio-ffmpeg)")
    if "mcap" in exports:
        from formation_mpc.outputs.export_mcap import require_mcap

        require_mcap()
    return exports


def _write_outputs(
    result: object, out: Path, plot: bool, animate: bool, animation_format: str, exports: list[str]
) -> None:
    """Write the figure, animation and exports a ``run`` asked for into ``out``."""
    scenario, log = result.scenario, result.log  # type: ignore[attr-defined]
    if plot:
        from formation_mpc.outputs.plots import run_figure, save_figure

        save_figure(run_figure(scenario, log, result.metrics), out / "figure.png")  # type: ignore[attr-defined]
        typer.echo(f"wrote {out / 'figure.png'}", err=True)
    if animate:
        from formation_mpc.outputs.animation import frame_indices, write_animation
        from formation_mpc.outputs.progress import progress_bar

        target = out / f"animation.{animation_format}"
        total = frame_indices(log.states.shape[0], scenario.settings.mpc.dt).size
        with progress_bar("animation frames", total) as advance:
            frames = write_animation(scenario, log, target, progress=lambda done, _n: advance(to=done))
        typer.echo(f"wrote {target} ({frames} frames)", err=True)
    if "mcap" in exports:
        from formation_mpc.outputs.export_mcap import write_mcap

        write_mcap(scenario, log, out / "run.mcap", metrics=result.metrics)  # type: ignore[attr-defined]
        typer.echo(f"wrote {out / 'run.mcap'}", err=True)


@app.command()
def run(
    strategy: StrategyOpt = None,
    path: PathOpt = "straight",
    formation: FormationOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the run's noise draws.")] = None,
    world: WorldOpt = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for trajectory.csv, metrics.json, config.toml.")
    ] = None,
    preset: PresetOpt = None,
    plot: Annotated[
        bool, typer.Option("--plot", help="Also write OUT/figure.png: tracking, speeds, formation.")
    ] = False,
    animate: Annotated[
        bool, typer.Option("--animate", help="Also write OUT/animation.gif (or .mp4: --animation-format).")
    ] = False,
    animation_format: Annotated[
        str, typer.Option("--animation-format", help="gif (default) or mp4 (needs ffmpeg).")
    ] = "gif",
    export: Annotated[
        str | None, typer.Option("--export", help="Also write the run as: mcap (OUT/run.mcap, Foxglove).")
    ] = None,
    view: Annotated[
        bool, typer.Option("--view", help="Also write OUT/view.html: the interactive replay (offline).")
    ] = False,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the metrics as JSON on stdout (instead of one line).")
    ] = False,
) -> None:
    """Simulate one strategy on one path."""
    backend = _check_backend(backend)
    duration = _check_duration(duration)
    seed = _check_seed(seed)
    out = _check_out(out)
    exports = _check_outputs(out, plot, animate, animation_format, export)
    _check_view(out, view)
    from formation_mpc.api import simulate
    from formation_mpc.outputs.progress import progress_bar, shown

    with progress_bar("simulating", 1.0, unit="s") as advance:
        result = simulate(
            strategy=strategy, path=path, config_file=config, overrides=_with_formation(set_, formation),
            backend=backend, duration_s=duration, seed=seed, world=world, preset=preset,
            progress=(lambda t, cap: advance(to=t, total=cap)) if shown() else None,
        )
        ended = result.metrics["sim_time_s"]
        advance(to=ended, total=ended)  # a run that reached its goal early ends the bar full
    if out is not None:
        _save_run(result, out)
        _write_outputs(result, out, plot, animate, animation_format, exports)
        if view:
            _write_view(result, out / "view.html")
    _print_metrics(result.metrics, json_out)
    noise = result.scenario.settings.noise
    if seed is None and any(v for k, v in vars(noise).items() if k != "seed"):
        typer.echo(f"seed {result.metrics['seed']} (drawn; rerun with --seed {result.metrics['seed']} "
                   "to repeat this noisy run)", err=True)
    if result.metrics["solver_failures"]:
        typer.echo(f"warning: {result.metrics['solver_failures']} robot steps used a fallback plan", err=True)


@app.command()
def compare(
    strategies: Annotated[
        str | None,
        typer.Option("--strategies", help="Comma-separated strategies (default: preset's, or single,dual)."),
    ] = None,
    paths: Annotated[str, typer.Option("--paths", help="Comma-separated paths (names or CSV files).")] = (
        "straight,turn,curved"
    ),
    formation: FormationOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    world: WorldOpt = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for summary.csv, comparison.md and one folder per run.")
    ] = Path("results"),
    seed: Annotated[
        int | None,
        typer.Option("--seed", help="Seed of the grid; every run's seed derives from it (default: drawn)."),
    ] = None,
    preset: PresetOpt = None,
    runs: RunsOpt = 1,
    noise_position: NoisePositionOpt = None,
    noise_heading: NoiseHeadingOpt = None,
    noise_actuation: NoiseActuationOpt = None,
) -> None:
    """Run every strategy on every path; print and write the comparison with the paper's tables."""
    from formation_mpc.settings.schema import STRATEGIES, STRATEGY_VARIANTS

    backend = _check_backend(backend)
    duration = _check_duration(duration)
    seed = _check_seed(seed)
    out = _check_out(out)
    runs = _check_runs(runs)
    strategies = _preset_strategies(preset, strategies, "single,dual")
    strategy_list = _split(strategies, "--strategies", (*STRATEGIES, *STRATEGY_VARIANTS))
    path_list = _split(paths, "--paths", None)
    noise = _noise(noise_position, noise_heading, noise_actuation)
    overrides = _with_formation([*noise, *(set_ or [])], formation)
    from formation_mpc.world.scenarios import path_labels

    path_labels(path_list, "--paths")  # refuses the same path listed twice
    from formation_mpc.experiments.compare import run_grid, write_comparison

    with _lines_progress("compare", len(strategy_list) * len(path_list)) as say:
        results = run_grid(
            strategy_list, path_list, config_file=config, overrides=overrides,
            backend=backend,
            duration_s=duration, progress=lambda m: say(_short(m)), seed=seed, world=world,
            preset=preset,
        )
    table = write_comparison(results, out)
    typer.echo(table)
    typer.echo(f"wrote {out / 'summary.csv'} and {out / 'comparison.md'}", err=True)
    if runs > 1:
        grid = GridSpec(
            tuple(strategy_list), tuple(path_list), seed=seed, config_file=config, overrides=tuple(overrides),
            backend=backend, duration_s=duration, preset=preset, world=world,
        )
        _intervals(out, grid, runs)


@app.command()
def bench(
    json_file: Annotated[
        Path | None, typer.Option("--json", help="Also write the measurements to this JSON file.")
    ] = None,
    quick: Annotated[bool, typer.Option("--quick", help="A short version (a few seconds).")] = False,
) -> None:
    """Solver and simulation speed: QP, robot and simulation step times, real-time margin, scaling."""
    if json_file is not None and json_file.is_dir():
        raise InputError(f"--json: {json_file} is a folder, expected a file name")
    if json_file is not None and not json_file.parent.exists():
        raise InputError(f"--json: folder {json_file.parent} does not exist")
    import json

    from formation_mpc.experiments.bench import format_report, run_bench

    report = run_bench(quick=quick, progress=lambda message: typer.echo(f"bench: {message}", err=True))
    typer.echo(format_report(report))
    if json_file is not None:
        json_file.write_text(json.dumps(report.to_dict(), indent=2) + "\n", encoding="utf-8")
        typer.echo(f"wrote {json_file}", err=True)


@app.command()
def reproduce(
    out: Annotated[
        Path, typer.Option("--out", help="Folder for report.md, figures, animations and one folder per run.")
    ] = Path("reproduction"),
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="Write the figures.")] = True,
    animate: Annotated[bool, typer.Option("--animate/--no-animate", help="Write one GIF per run.")] = True,
    seed: Annotated[
        int | None,
        typer.Option("--seed", help="Seed of the grid; every run's seed derives from it (default: drawn)."),
    ] = None,
    preset: PresetOpt = None,
    columns: Annotated[
        bool,
        typer.Option(
            "--columns/--no-columns",
            help="Also run paper-scripts (or, with --preset, the default) for the side-by-side table.",
        ),
    ] = True,
    runs: RunsOpt = 1,
    noise_position: NoisePositionOpt = None,
    noise_heading: NoiseHeadingOpt = None,
    noise_actuation: NoiseActuationOpt = None,
) -> None:
    """The paper's experiment grid: Tables II and III beside ours, its findings checked, figures."""
    backend = _check_backend(backend)
    duration = _check_duration(duration)
    seed = _check_seed(seed)
    out = _check_out(out)
    runs = _check_runs(runs)
    overrides = _overrides([*_noise(noise_position, noise_heading, noise_actuation), *(set_ or [])])
    from formation_mpc.experiments.reproduce import PAPER_PATH_ORDER, PAPER_STRATEGIES
    from formation_mpc.experiments.reproduce import reproduce as run_reproduction

    strategies = _preset_strategies(preset, None, ",".join(PAPER_STRATEGIES))
    beside = (["default"] if preset is not None else ["paper-scripts"]) if columns else []
    cells = len(PAPER_STRATEGIES) * len(PAPER_PATH_ORDER)
    grid = GridSpec(
        tuple((strategies or "").split(",")), PAPER_PATH_ORDER, seed=seed, config_file=config,
        overrides=tuple(overrides), backend=backend, duration_s=duration, preset=preset,
    )
    with _lines_progress("reproduce", cells * (2 if animate else 1)) as say:
        _, _, findings = run_reproduction(out, grid, plot=plot, animate=animate, echo=say, beside=beside)
    for f in findings:
        typer.echo(f"[{'x' if f.reproduced else ' '}] ({f.key}) {f.path}: {f.claim}; {f.evidence}")
    typer.echo(f"{sum(f.reproduced for f in findings)} of {len(findings)} findings reproduced; "
               f"report: {out / 'report.md'}")
    if runs > 1:
        _intervals(out, grid, runs)


@app.command("config")
def config_keys(
    section: Annotated[
        str | None, typer.Option("--section", help="Only this section, e.g. mpc or formation.")
    ] = None,
) -> None:
    """Every settings key: type, default, unit, accepted range and what it does."""
    from formation_mpc.settings.docs import settings_text

    typer.echo(settings_text(section), nl=False)


class _Progress:
    """Sweep progress on stderr: a bar redrawn in place on a terminal, else one line per run."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, row: dict) -> None:
        ttg = row.get("time_to_goal_s")
        outcome = f"goal in {ttg:.2f} s" if ttg is not None else row.get("outcome", "?")
        what = f"run {row['run']} {row['strategy']} {row['path']}: {outcome}"
        if self.tty:
            filled = int(30 * done / total)
            bar = "#" * filled + "." * (30 - filled)
            sys.stderr.write(f"\rsweep [{bar}] {done}/{total} {what:<50.50}")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        else:
            typer.echo(f"sweep: {done}/{total} {what}", err=True)


@app.command()
def sweep(
    paths: Annotated[str, typer.Option("--paths", help="Comma-separated paths (names or CSV files).")],
    runs: Annotated[int, typer.Option("--runs", help="Runs of every strategy on every path.")],
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Folder for sweep.csv, summary.csv, the journal and sweep.parquet (with pyarrow)."
        ),
    ],
    strategies: Annotated[
        str | None, typer.Option("--strategies", help="Comma-separated strategies (default: the preset's).")
    ] = None,
    preset: PresetOpt = None,
    seed: Annotated[int, typer.Option("--seed", help="Sweep seed; every run's seed derives from it.")] = 0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    engine: Annotated[
        str | None,
        typer.Option("--engine", help="local (process pool, default) or dask (default with --scheduler)."),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786.")
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Worker processes (default: the number of CPUs).")
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Skip the runs already in OUT/sweep.partial.csv.")
    ] = False,
    world: WorldOpt = None,
) -> None:
    """Every strategy on every path, --runs times with per-run seeds; means and 95% intervals."""
    from formation_mpc.settings.schema import STRATEGIES, STRATEGY_VARIANTS

    backend = _check_backend(backend)
    duration = _check_duration(duration)
    seed = _check_seed(seed)
    out = _check_out(out)
    if not 1 <= runs <= 1_000_000:
        raise InputError(f"--runs: expected 1 to 1000000 runs, got {runs}")
    if engine is None:
        engine = "dask" if scheduler is not None else "local"
    if engine not in ("local", "dask"):
        raise InputError(
            f"--engine: expected local or dask, got {engine!r}" + did_you_mean(engine, ("local", "dask"))
        )
    if scheduler is not None and engine != "dask":
        raise InputError("--scheduler: a Dask scheduler needs --engine dask")
    if scheduler is not None and workers is not None:
        raise InputError("--workers: not used with --scheduler (the cluster has its own workers)")
    most = 4 * (os.cpu_count() or 1)  # each worker holds a simulator in memory (about 200 MB)
    if workers is not None and not 1 <= workers <= most:
        raise InputError(f"--workers: expected 1 to {most} worker processes (4 per CPU), got {workers}")
    strategies = _preset_strategies(preset, strategies, None)
    if strategies is None:
        raise InputError("--strategies: expected a comma-separated list of strategies (or a --preset)")
    strategy_list = _split(strategies, "--strategies", (*STRATEGIES, *STRATEGY_VARIANTS))
    path_list = _split(paths, "--paths", None)
    from formation_mpc.world.scenarios import path_labels

    path_labels(path_list, "--paths")  # refuses the same path listed twice
    from formation_mpc.experiments.sweep import plan_sweep, run_sweep
    from formation_mpc.experiments.sweep_results import summary_table

    tasks = plan_sweep(
        strategy_list, path_list, runs, seed=seed, config_file=config, overrides=_overrides(set_),
        backend=backend, duration_s=duration, preset=preset, world=world,
    )
    partial = out / "sweep.partial.csv"
    try:
        result = run_sweep(
            tasks, out, engine_name=engine, workers=workers, scheduler=scheduler, resume=resume,
            progress=_Progress(),
        )
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", None)  # SIGTERM
        typer.echo(
            f"sweep: {'terminated' if signum else 'interrupted'}; finished runs are in {partial}: "
            "run the same command with --resume",
            err=True,
        )
        if signum:
            typer.echo("error: terminated", err=True)
            raise typer.Exit(128 + signum) from None
        raise
    except OSError as exc:
        raise InputError(f"--out: cannot write into {out} ({exc.strerror or exc})") from None
    if result.resumed:
        typer.echo(f"sweep: {result.resumed} of {len(tasks)} runs taken from {partial}", err=True)
    typer.echo(summary_table(result.summary), nl=False)
    typer.echo(f"wrote {', '.join(str(f) for f in result.files)}", err=True)

# -- a saved run: view, plot, animate, export it without re-running --------------------------------------

RunDirArg = Annotated[Path, typer.Argument(help="A run folder written by run --out.", show_default=False)]


def _check_view(out: Path | None, view: bool) -> None:
    """``--view`` needs ``--out`` and plotly; checked before simulating."""
    if view:
        if out is None:
            raise InputError("--view: needs --out DIR to write into")
        from formation_mpc.outputs.view import require_plotly

        require_plotly()


def _write_view(result: object, target: Path) -> None:
    from formation_mpc.outputs.view import write_view

    try:
        write_view(result.scenario, result.log, target)  # type: ignore[attr-defined]
    except OSError as exc:
        raise InputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    typer.echo(f"wrote {target}", err=True)


@contextmanager
def _lines_progress(description: str, total: int) -> Iterator[Callable[[str], None]]:
    """Yields ``say(line)`` for a command's per-item lines: on a terminal a bar (elapsed, ETA) that
    advances on lines starting ``[`` or naming a run, else each line on stderr as before."""
    from formation_mpc.outputs.progress import progress_bar, shown

    if not shown():
        yield lambda line: typer.echo(line, err=True)
        return
    with progress_bar(description, total) as advance:
        yield lambda line: advance(by=0.0 if line.startswith(("figure", "wrote")) else 1.0, note=line[:70])


def _print_metrics(metrics: dict, as_json: bool) -> None:
    """The run's result on stdout: one line, or with ``--json`` the metrics as JSON."""
    if as_json:
        from formation_mpc.outputs.io import metrics_json

        typer.echo(metrics_json(metrics), nl=False)
    else:
        typer.echo(_short(metrics))


def _load_run(run_dir: Path) -> object:
    from formation_mpc.api import RunResult

    return RunResult.load(run_dir)


@app.command("view")
def view_command(
    run_dir: RunDirArg,
    out: Annotated[
        Path | None, typer.Option("--out", help="HTML file to write (default: RUN_DIR/view.html).")
    ] = None,
) -> None:
    """Write RUN_DIR/view.html: play, pause and scrub through a saved run in any browser, offline."""
    from formation_mpc.outputs.view import require_plotly

    require_plotly()
    result = _load_run(run_dir)
    _write_view(result, out if out is not None else run_dir / "view.html")


@app.command("plot")
def plot_command(run_dir: RunDirArg) -> None:
    """Write RUN_DIR/figure.png from a saved run: the figure of run --plot."""
    _check_outputs(run_dir, True, False, "gif", None)
    _write_outputs(_load_run(run_dir), run_dir, True, False, "gif", [])


@app.command("animate")
def animate_command(
    run_dir: RunDirArg,
    animation_format: Annotated[
        str, typer.Option("--format", help="gif (default) or mp4 (needs ffmpeg).")
    ] = "gif",
) -> None:
    """Write RUN_DIR/animation.gif (or .mp4) from a saved run."""
    _check_outputs(run_dir, False, True, animation_format, None)
    _write_outputs(_load_run(run_dir), run_dir, False, True, animation_format, [])


@app.command("export")
def export_command(
    run_dir: RunDirArg,
    export_format: Annotated[
        str, typer.Option("--format", help="mcap (RUN_DIR/run.mcap, Foxglove).")
    ] = "mcap",
) -> None:
    """Write a saved run in another format: mcap (RUN_DIR/run.mcap) for Foxglove and ROS tools."""
    exports = _check_outputs(run_dir, False, False, "gif", export_format)
    result = _load_run(run_dir)
    _write_outputs(result, run_dir, False, False, "gif", exports)


def _version(value: bool) -> None:
    if value:
        from formation_mpc import __version__

        typer.echo(f"formation-mpc {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit."),
    ] = False,
    no_progress: Annotated[
        bool, typer.Option("--no-progress", help="No progress bars (they are drawn only on a terminal).")
    ] = False,
) -> None:
    """Simulate, compare and benchmark decentralized MPC of robot teams carrying a payload in formation."""
    from formation_mpc.outputs.progress import set_enabled

    set_enabled(not no_progress)


@app.command()
def presets() -> None:
    """List the named configurations for --preset, one a line: name, strategies, what it is."""
    from formation_mpc.settings.presets import presets_listing

    typer.echo(presets_listing())


def _noise(position: float | None, heading: float | None, actuation: float | None) -> list[str]:
    """``--set`` overrides of the measurement and actuation noise options that were given."""
    items = []
    for key, value, option in (
        ("measurement_position_std", position, "--noise-position"),
        ("measurement_heading_std", heading, "--noise-heading"),
        ("actuation_std", actuation, "--noise-actuation"),
    ):
        if value is None:
            continue
        if not (math.isfinite(value) and 0 <= value <= 100):
            raise InputError(f"{option}: expected a standard deviation in [0, 100], got {value}")
        items.append(f"noise.{key}={value!r}")
    return items


def _check_runs(runs: int) -> int:
    if not 1 <= runs <= 1_000_000:
        raise InputError(f"--runs: expected 1 to 1000000 runs, got {runs}")
    return runs


def _intervals(out: Path, grid: GridSpec, runs: int) -> None:
    """The grid ``runs`` times: OUT/intervals.md and OUT/runs.csv; the judged findings printed.

    Without ``--seed`` the seeded runs use grid seed 0, so ``intervals.md`` repeats.
    """
    from dataclasses import replace

    from formation_mpc.experiments.intervals_report import write_interval_report

    grid = replace(grid, seed=0) if grid.seed is None else grid
    _, judgements = write_interval_report(out, grid, runs, progress=_Progress())
    for j in judgements:
        typer.echo(f"({j.key}) {j.path}: {j.claim}: {j.verdict}; {j.evidence}")
    typer.echo(f"wrote {out / 'intervals.md'} and {out / 'runs.csv'}", err=True)


@app.command()
def tune(
    strategy: StrategyOpt = None,
    preset: PresetOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    paths: Annotated[
        str, typer.Option("--paths", help="Comma-separated paths scored.")
    ] = "turn,curved,composite",
    formations: Annotated[
        str, typer.Option("--formations", help="Comma-separated formation shapes scored.")
    ] = "square,grid:3x2:0.5",
    runs: Annotated[int, typer.Option("--runs", help="Seeded runs per path and formation in a trial.")] = 4,
    trials: Annotated[int, typer.Option("--trials", help="Trials the study holds when done.")] = 30,
    jobs: Annotated[int, typer.Option("--jobs", help="Processes adding trials to the study.")] = 1,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the sampler and of the runs.")] = 0,
    noise_position: Annotated[float, typer.Option("--noise-position", help="Measurement noise (m).")] = 0.02,
    noise_heading: Annotated[float, typer.Option("--noise-heading", help="Heading noise (rad).")] = 0.02,
    noise_actuation: Annotated[float, typer.Option("--noise-actuation", help="Input noise.")] = 0.04,
    storage: Annotated[
        Path | None, typer.Option("--storage", help="Optuna journal file (default OUT/study.journal).")
    ] = None,
    study_name: Annotated[str, typer.Option("--study", help="Study name in the journal.")] = "tune",
    enqueue: Annotated[
        list[Path] | None, typer.Option("--enqueue", help="A settings TOML to try early (repeatable).")
    ] = None,
    params: Annotated[
        str | None, typer.Option("--params", help="Comma-separated settings to search (default: all).")
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for trials.csv, pareto.csv, best.toml, pareto.png.")
    ] = Path("results/tune"),
) -> None:
    """Search the settings the paper leaves open: success, deviation and time over seeded noisy runs."""
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise InputError('tune needs Optuna: pip install "formation-mpc[tune]"') from None
    seed = _check_seed(seed)
    out = _check_out(out)
    if not 1 <= trials <= 100_000:
        raise InputError(f"--trials: expected 1 to 100000 trials, got {trials}")
    if not 1 <= jobs <= 256:
        raise InputError(f"--jobs: expected 1 to 256 processes, got {jobs}")
    if not study_name.strip():
        raise InputError("--study: expected a name")
    storage = storage if storage is not None else out / "study.journal"
    if storage.exists() and storage.is_dir():
        raise InputError(f"--storage: {storage} is a folder, expected a file name")
    from formation_mpc.experiments.tune import describe, plan_evaluation, run_study
    from formation_mpc.experiments.tune_results import write_results
    from formation_mpc.settings.schema import resolve_settings

    overrides = _overrides([*_noise(noise_position, noise_heading, noise_actuation), *(set_ or [])])
    ev = plan_evaluation(
        strategy, config, overrides, _split(paths, "--paths", None), _split(formations, "--formations", None),
        runs, seed, _split(params, "--params", None) if params is not None else None, preset,
    )
    out.mkdir(parents=True, exist_ok=True)
    storage.parent.mkdir(parents=True, exist_ok=True)

    def progress(study, target: int) -> None:  # noqa: ANN001
        trials = study.get_trials(deepcopy=False)
        done = [t for t in trials if t.values is not None]
        failed = sum(t.state.name == "FAIL" for t in trials)
        if done:
            last = max(done, key=lambda t: t.datetime_complete)
            note = f" ({failed} failed)" if failed else ""
            typer.echo(f"tune: {len(done)}/{target} trial {last.number}: {describe(last)}{note}", err=True)

    try:
        start = [resolve_settings(strategy, f, overrides, preset=preset) for f in enqueue or []]
        study = run_study(storage, study_name, seed, ev, trials, jobs, progress, start)
    except KeyboardInterrupt:
        typer.echo(f"tune: interrupted; the finished trials are in {storage}: run the same command to resume",
                   err=True)
        raise
    files = write_results(study, ev, out, "formation-mpc tune " + " ".join(sys.argv[2:]))
    typer.echo(f"wrote {', '.join(str(f) for f in files)}", err=True)
    if files and out / "pareto.png" not in files:
        typer.echo('warning: no pareto.png: the plot needs matplotlib: pip install "formation-mpc[tune]"',
                   err=True)



def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    """Library warnings (repaired input) as ``warning: ...`` lines; others as Python shows them."""
    if category.__module__.startswith("formation_mpc"):
        typer.echo(f"warning: {message}", err=True)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def _click_errors() -> tuple[type[Exception], type[Exception], tuple[type[Exception], ...]]:
    """Click's ``UsageError``, ``ClickException`` and ``NoArgsIsHelpError`` as typer raises them.

    Typer may vendor its own copy of click, so the classes are found from
    ``typer.BadParameter`` rather than imported from ``click``.
    """
    by_name = {c.__name__: c for c in typer.BadParameter.__mro__}
    usage = by_name["UsageError"]
    no_args = getattr(sys.modules[usage.__module__], "NoArgsIsHelpError", None)
    return usage, by_name["ClickException"], (no_args,) if no_args is not None else ()


def _usage_error(exc: Exception) -> str:
    """A click usage error as one line naming the command and where to find help."""
    message = " ".join(exc.format_message().split())
    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path if ctx is not None else "formation-mpc"
    return f"error: {command}: {message} (see {command} --help)"


_FILE_OPTIONS = ("--out", "--config", "--json", "--world")


def _refuse_empty_names(argv: list[str]) -> None:
    """An empty file or folder name is refused: as a path it would mean the current folder."""
    for i, arg in enumerate(argv):
        option, eq, value = arg.partition("=")
        if option not in _FILE_OPTIONS:
            continue
        if not eq:
            if i + 1 >= len(argv):
                continue
            value = argv[i + 1]
        if not value.strip():
            raise InputError(f"{option}: expected a name, got {value!r}")


def main() -> None:
    """Entry point: bad input becomes one ``error:`` line and exit status 2."""
    usage_error, click_exception, no_args_is_help = _click_errors()
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            _refuse_empty_names(sys.argv[1:])
            code = app(standalone_mode=False, prog_name="formation-mpc")
        except no_args_is_help as exc:
            ctx = getattr(exc, "ctx", None)
            typer.echo(ctx.get_help() if ctx is not None else str(exc))
            sys.exit(2)
        except usage_error as exc:
            typer.echo(_usage_error(exc), err=True)
            sys.exit(2)
        except click_exception as exc:
            typer.echo(f"error: {' '.join(exc.format_message().split())}", err=True)
            sys.exit(getattr(exc, "exit_code", 1) or 1)
        except InputError as exc:
            typer.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except (KeyboardInterrupt, typer.Abort):
            typer.echo("error: interrupted", err=True)
            sys.exit(130)
    if code == 130:  # typer turns Ctrl-C into exit status 130
        typer.echo("error: interrupted", err=True)
    if isinstance(code, int) and code:
        sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
