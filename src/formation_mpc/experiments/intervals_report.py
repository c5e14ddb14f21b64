"""``intervals.md``: the paper's tables with a 95% interval in every cell, and its findings judged."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from formation_mpc.experiments.findings import HOLDS, UNDECIDED, Judgement, judge, show_interval
from formation_mpc.experiments.grid_spec import GridSpec, settings_notes
from formation_mpc.experiments.sweep_results import rows_csv, summarize
from formation_mpc.outputs.paper_results import PAPER_DEVIATION_M, PAPER_TIME_TO_GOAL_S
from formation_mpc.outputs.report import STRATEGY_NAMES


def intervals_markdown(
    rows: Sequence[dict[str, Any]], judgements: Sequence[Judgement], notes: Sequence[str] = ()
) -> str:
    """The tables (ours with intervals beside the paper's) and the judged findings."""
    cells = summarize(list(rows))
    runs = max((c.runs for c in cells), default=0)
    lines = [
        "# The paper's tables and findings from seeded runs",
        "",
        f"{runs} seeded runs per configuration and path. Every cell is the mean with its 95% interval: "
        "Wilson's score interval for the success rate, Student's t for the means; time to goal over the "
        "runs that reached the goal.",
        *(["", *notes] if notes else []),
        "",
        "| configuration | path | runs | success rate | time to goal (s) | paper | deviation mean (m) "
        "| paper | deviation max (m) | paper |",
        "|---|---|---:|---|---|---:|---|---:|---|---:|",
    ]
    for c in cells:
        key = (c.strategy, c.path)
        paper_t = PAPER_TIME_TO_GOAL_S.get(key)
        paper_d = PAPER_DEVIATION_M.get(key, (None, None))
        m = c.metrics
        lines.append(
            f"| {STRATEGY_NAMES.get(c.strategy, c.strategy)} | {c.path} | {c.runs} | "
            f"{show_interval(c.success, 2)} | "
            f"{show_interval(m['time_to_goal_s'], 2)} | {_num(paper_t, 1)} | "
            f"{show_interval(m['formation_deviation_mean_m'], 4)} | {_num(paper_d[0], 4)} | "
            f"{show_interval(m['formation_deviation_max_m'], 4)} | {_num(paper_d[1], 4)} |"
        )
    counts = {v: sum(j.verdict == v for j in judgements) for v in (HOLDS, "does not hold", UNDECIDED)}
    lines += [
        "",
        "## The paper's findings",
        "",
        "Judged from Welch's 95% interval of the difference of the two means: **holds** when it lies "
        "wholly on the claimed side, **does not hold** when wholly on the other (or within the "
        "resolution of a tie), **undecided** when it reaches across.",
        "",
        f"{counts[HOLDS]} hold, {counts['does not hold']} do not hold, {counts[UNDECIDED]} undecided.",
        "",
    ]
    for j in judgements:
        lines.append(f"- ({j.key}) {j.path}: {j.claim}: **{j.verdict}**; {j.evidence}")
    return "\n".join(lines) + "\n"


def _num(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def write_interval_report(
    out: Path,
    grid: GridSpec,
    runs: int,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> tuple[str, list[Judgement]]:
    """Run the grid ``runs`` times (:func:`~formation_mpc.experiments.replicated.run_replicates`),
    write ``runs.csv`` and ``intervals.md`` into ``out``; return the Markdown and the judgements.

    ``grid.seed`` must be given: the intervals are of seeded runs.
    """
    from formation_mpc.experiments.replicated import run_replicates
    from formation_mpc.outputs.io import write_atomic

    rows = run_replicates(grid, runs, progress=progress)
    judgements = judge(rows)
    notes = [f"Grid seed {grid.seed}; every run's seed derives from it, its strategy, path and number."]
    markdown = intervals_markdown(rows, judgements, notes + settings_notes(grid))
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "runs.csv", rows_csv(rows, list(rows[0])))
    write_atomic(out / "intervals.md", markdown)
    return markdown, judgements
