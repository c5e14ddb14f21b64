"""The ``formation-mpc`` command line: a thin layer over the library.

Heavy modules (numpy, scipy, the solvers, matplotlib) are imported inside the
commands, so ``formation-mpc --help`` starts quickly.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from formation_mpc.errors import InputError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Simulate, compare and benchmark decentralized MPC of robot teams carrying a payload in formation.",
)

StrategyOpt = Annotated[
    Optional[str],
    typer.Option("--strategy", help="single or dual (default: the config's, else single)."),
]
PathOpt = Annotated[
    str, typer.Option("--path", help="straight, turn, curved, or a waypoint CSV file (header x,y).")
]
ConfigOpt = Annotated[
    Optional[Path], typer.Option("--config", help="TOML file with some or all settings.")
]
SetOpt = Annotated[
    Optional[list[str]],
    typer.Option("--set", help="Override one setting, e.g. --set mpc.horizon=10 (repeatable)."),
]
BackendOpt = Annotated[str, typer.Option("--backend", help="dense (DAQP, default) or cvxpy (oracle).")]
DurationOpt = Annotated[
    Optional[float], typer.Option("--duration", help="Cap on simulated time (s).")
]


def _check_backend(name: str) -> str:
    from formation_mpc.mpc import BACKEND_NAMES

    if name not in BACKEND_NAMES:
        raise InputError(f"--backend: expected one of {', '.join(BACKEND_NAMES)}, got {name!r}")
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


def _check_out(out: Path | None) -> Path | None:
    if out is not None and out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    return out


def _split(value: str, option: str, allowed: tuple[str, ...] | None) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise InputError(f"{option}: expected a comma-separated list, got {value!r}")
    if allowed is not None:
        for item in items:
            if item not in allowed:
                raise InputError(f"{option}: unknown {item!r}; expected some of {', '.join(allowed)}")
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


@app.command()
def run(
    strategy: StrategyOpt = None,
    path: PathOpt = "straight",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    out: Annotated[
        Optional[Path], typer.Option("--out", help="Folder for trajectory.csv, metrics.json, config.toml.")
    ] = None,
) -> None:
    """Simulate one strategy on one path."""
    backend = _check_backend(backend)
    duration = _check_duration(duration)
    out = _check_out(out)
    from formation_mpc.api import simulate

    result = simulate(
        strategy=strategy, path=path, config_file=config, overrides=set_ or [], backend=backend,
        duration_s=duration,
    )
    if out is not None:
        result.save(out)
    typer.echo(_short(result.metrics))
    if result.metrics["solver_failures"]:
        typer.echo(f"warning: {result.metrics['solver_failures']} robot steps used a fallback plan", err=True)


@app.command()
def compare(
    strategies: Annotated[str, typer.Option("--strategies", help="Comma-separated strategies.")] = "single,dual",
    paths: Annotated[str, typer.Option("--paths", help="Comma-separated paths (names or CSV files).")] = (
        "straight,turn,curved"
    ),
    config: ConfigOpt = None,
    set_: SetOpt = None,
    backend: BackendOpt = "dense",
    duration: DurationOpt = None,
    out: Annotated[
        Path, typer.Option("--out", help="Folder for summary.csv, comparison.md and one folder per run.")
    ] = Path("results"),
) -> None:
    """Run every strategy on every path; print and write the comparison with the paper's tables."""
    from formation_mpc.config import STRATEGIES

    backend = _check_backend(backend)
    duration = _check_duration(duration)
    out = _check_out(out)
    strategy_list = _split(strategies, "--strategies", STRATEGIES)
    path_list = _split(paths, "--paths", None)
    from formation_mpc.compare import run_grid, write_comparison

    results = run_grid(
        strategy_list, path_list, config_file=config, overrides=set_ or [], backend=backend,
        duration_s=duration, progress=lambda m: typer.echo(_short(m), err=True),
    )
    table = write_comparison(results, out)
    typer.echo(table)
    typer.echo(f"wrote {out / 'summary.csv'} and {out / 'comparison.md'}", err=True)


def main() -> None:
    """Entry point: bad input becomes one ``error:`` line and exit status 2."""
    try:
        app()
    except InputError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("error: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    main()
