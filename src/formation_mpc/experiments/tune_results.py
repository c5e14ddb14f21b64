"""Results of a tuning study: every trial and the Pareto front as CSV, the best settings as TOML, a plot."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from formation_mpc.experiments.sweep_results import rows_csv
from formation_mpc.experiments.tune import (
    NO_SUCCESS_TIME_RATIO,
    OBJECTIVES,
    SPACE,
    Evaluation,
    apply_params,
    baseline_params,
)
from formation_mpc.outputs.io import write_atomic
from formation_mpc.settings.schema import NoiseSettings, to_toml

DEVIATION_TARGET_M = 0.15
TIME_TARGET_RATIO = 1.15


def trial_rows(trials: list[Any], front: set[int]) -> list[dict[str, Any]]:
    """One row per complete trial: number, baseline, on the front, objectives, parameters."""
    rows = []
    for t in trials:
        row: dict[str, Any] = {
            "trial": t.number,
            "baseline": bool(t.user_attrs.get("baseline", False)),
            "pareto": t.number in front,
        }
        row.update({k: float(v) for k, v in zip(OBJECTIVES, t.values, strict=True)})
        row.update({p.key: t.params.get(p.key) for p in SPACE})
        rows.append(row)
    return rows


def best_trial(trials: list[Any]) -> Any:
    """The trial to ship: highest success rate, then meeting the targets, then least deviation.

    Targets: 95th-percentile deviation at most 0.15 m, time to goal at most
    1.15 times the paper's single leader's.
    """
    def key(t: Any) -> tuple:
        success, deviation, ratio = t.values
        return (-success, deviation > DEVIATION_TARGET_M, ratio > TIME_TARGET_RATIO, deviation, ratio)

    return min(trials, key=key)


def write_results(study: Any, ev: Evaluation, out: Path, command: str) -> list[Path]:
    """Write ``trials.csv``, ``pareto.csv``, ``best.toml`` and ``pareto.png`` (matplotlib) into ``out``."""
    from optuna.trial import TrialState

    out.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not trials:
        return []
    front = {t.number for t in study.best_trials}
    rows = trial_rows(trials, front)
    columns = list(rows[0])
    files = [out / "trials.csv", out / "pareto.csv", out / "best.toml"]
    write_atomic(files[0], rows_csv(rows, columns))
    write_atomic(files[1], rows_csv([r for r in rows if r["pareto"]], columns))
    best = best_trial(trials)
    baseline = next((t for t in trials if t.user_attrs.get("baseline")), None)
    header = [
        f"# Found by: {command}",
        f"# Study {study.study_name!r}: {len(trials)} complete trials; this is trial {best.number}.",
        f"# Scored on {ev.runs} seeded runs per path ({', '.join(n for n, _ in ev.paths)}) and formation "
        f"({', '.join(ev.formations)}), study seed {ev.seed}.",
        "# success rate {:.3f}, deviation p95 {:.3f} m, time x{:.3f} of the paper's single leader".format(
            *best.values
        ),
    ]
    if baseline is not None:
        header.append(
            "# the paper's Table I in the same study (trial {}): success rate {:.3f}, "
            "deviation p95 {:.3f} m, time x{:.3f}".format(baseline.number, *baseline.values)
        )
    n = ev.base.noise
    header.append(
        f"# scored under noise: measurement {n.measurement_position_std} m, {n.measurement_heading_std} rad, "
        f"{n.measurement_speed_std} m/s; actuation {n.actuation_std}; start {n.initial_position_std} m. "
        "The file holds the controller only (no noise)."
    )
    # the controller, not the test conditions: the noise it was scored under is in the header
    params = baseline_params(ev.base.strategy.name) if best.user_attrs.get("baseline") else best.params
    settings = replace(apply_params(ev.base, params), noise=NoiseSettings())
    write_atomic(files[2], "\n".join(header) + "\n\n" + to_toml(settings))
    plot = _plot(rows, out / "pareto.png")
    return files + ([plot] if plot is not None else [])


def _plot(rows: list[dict[str, Any]], target: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    shown = [r for r in rows if r["time_ratio"] < NO_SUCCESS_TIME_RATIO]  # some run succeeded
    points = ax.scatter(
        [r["time_ratio"] for r in shown], [r["deviation_p95_m"] for r in shown],
        c=[r["success_rate"] for r in shown], cmap="viridis", vmin=0.0, vmax=1.0,
        s=[60 if r["pareto"] else 20 for r in shown],
        edgecolors=["k" if r["pareto"] else "none" for r in shown],
    )
    notes = [f"{len(rows) - len(shown)} of {len(rows)} trials: no run succeeded (not shown)"]
    for r in rows:
        if r["baseline"]:
            notes.append(
                "paper's Table I: success {:.2f}, deviation p95 {:.2f} m".format(
                    r["success_rate"], r["deviation_p95_m"]
                )
            )
            if r in shown:
                ax.scatter([r["time_ratio"]], [r["deviation_p95_m"]], marker="x", color="r", s=60)
    ax.text(0.02, 0.98, "\n".join(notes), transform=ax.transAxes, va="top", fontsize=8)
    ax.axhline(DEVIATION_TARGET_M, color="grey", lw=0.8, ls="--")
    ax.axvline(TIME_TARGET_RATIO, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("time to goal / paper's single leader without noise")
    ax.set_ylabel("deviation max, 95th percentile of runs (m)")
    ax.set_yscale("log")
    fig.colorbar(points, ax=ax, label="success rate")
    ax.set_title("Tuning study: every trial (ringed: Pareto front)")
    fig.tight_layout()
    tmp = target.with_name(target.name + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(target)
    return target
