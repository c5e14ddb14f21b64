"""Run a grid of strategies and paths; tabulate it beside the paper's Tables II and III.

The tables are :func:`formation_mpc.outputs.report.tables_markdown`, the same as in the
reproduction report.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from formation_mpc.errors import InputError
from formation_mpc.outputs.report import tables_markdown
from formation_mpc.world.scenarios import run_folder_name

SUMMARY_COLUMNS = (
    "strategy", "path", "backend", "seed", "robots", "outcome", "abort_reason", "reached_goal",
    "time_to_goal_s", "goal_reached_s", "sim_time_s", "steps", "formation_deviation_mean_m",
    "formation_deviation_max_m", "shape_error_mean_m", "shape_error_max_m", "payload_margin_m",
    "tracking_error_mean_m", "tracking_error_max_m",
    "min_pair_distance_m", "min_clearance_m", "contact_steps", "valid",
    "solver_failures", "qp_failures", "qp_solves", "solve_time_median_us",
    "robot_step_time_median_us", "iterations_mean", "time_in_single_s", "time_in_dual_s", "mode_switches",
    "wall_time_s", "realtime_factor",
)


def run_grid(
    strategies: list[str],
    paths: list[str],
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    seed: int | None = None,
    preset: str | None = None,
    world: Path | None = None,
) -> list[Any]:
    """Simulate every strategy on every path; returns the :class:`RunResult` list.

    All settings are resolved (and so validated) before the first run starts;
    with ``preset``, each strategy's settings start from that preset's.
    ``world`` is a world file (racks, arena) every run must clear. With
    ``seed``, each run's seed is :func:`formation_mpc.experiments.sweep.run_seed`
    of it (replicate 0, the same run as a sweep's first replicate); without,
    each run draws its own (or takes ``noise.seed`` from the settings). Every
    run's seed is in its metrics.
    """
    from formation_mpc.api import simulate
    from formation_mpc.experiments.sweep import run_seed
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.run_budget import check_run_budget
    from formation_mpc.world.formation import make_formation
    from formation_mpc.world.scenarios import path_labels, resolve_waypoints

    settings = {s: resolve_settings(s, config_file, overrides, preset=preset) for s in strategies}
    for s in settings.values():
        check_run_budget(s, make_formation(s.formation.shape, s.formation.spacing).size, duration_s)
    labels = path_labels(paths, "paths")
    folders = [run_folder_name(s, label) for s in strategies for label in labels]
    clash = next((f for i, f in enumerate(folders) if folders.index(f) != i), None)
    if clash is not None:
        raise InputError(f"paths: two runs would share the folder {clash}; rename one of the files")
    for p in paths:
        resolve_waypoints(p)
    if world is not None:
        from formation_mpc.world.obstacles import load_world

        world = load_world(world)
    results = []
    for strategy in strategies:
        for p, label in zip(paths, labels, strict=True):
            run = None if seed is None else run_seed(seed, strategy, label, 0)
            result = simulate(settings=settings[strategy], path=p, backend=backend, duration_s=duration_s,
                              world=world, seed=run)
            result.metrics["strategy"] = strategy  # the label asked for, e.g. a variant
            result.metrics["path"] = label  # distinct even where two files share a name
            result.scenario = replace(result.scenario, name=label)
            results.append(result)
            if progress is not None:
                progress(result.metrics)
    return results


def summary_csv(metrics: list[dict[str, Any]]) -> str:
    """One row per run with the columns of ``SUMMARY_COLUMNS``."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=SUMMARY_COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for m in metrics:
        writer.writerow({k: ("" if m.get(k) is None else m.get(k)) for k in SUMMARY_COLUMNS})
    return out.getvalue()


def write_comparison(results: list[Any], out_dir: Path) -> str:
    """Write every run's folder, ``summary.csv`` and ``comparison.md``; return the Markdown."""
    from formation_mpc.outputs.io import folder_lock, write_atomic

    out_dir = Path(out_dir)
    with folder_lock(out_dir, "comparison"):
        folders = [run_folder_name(r.metrics["strategy"], r.metrics["path"]) for r in results]
        _remove_old_runs(out_dir, set(folders))
        for r, folder in zip(results, folders, strict=True):
            r.save(out_dir / folder)
        metrics = [r.metrics for r in results]
        table = tables_markdown(metrics)
        write_atomic(out_dir / "summary.csv", summary_csv(metrics))
        write_atomic(out_dir / "comparison.md", table)
    return table


def _remove_old_runs(out_dir: Path, keep: set[str]) -> None:
    """Remove the run folders an earlier comparison in ``out_dir`` listed and this one does not write.

    Only the files a run writes (``RUN_FILES``) are removed, and a folder only
    once it is empty, so nothing else a user put there is lost.
    """
    from formation_mpc.outputs.io import RUN_FILES

    summary = out_dir / "summary.csv"
    try:
        rows = list(csv.DictReader(io.StringIO(summary.read_text(encoding="utf-8"))))
    except (OSError, UnicodeDecodeError, csv.Error):
        return
    for row in rows:
        if not row.get("strategy") or not row.get("path"):
            continue
        name = run_folder_name(row["strategy"], row["path"])
        folder = out_dir / name
        if name in keep or not folder.is_dir():
            continue
        for file in RUN_FILES:
            (folder / file).unlink(missing_ok=True)
        try:
            folder.rmdir()
        except OSError:
            pass  # something else is in it
