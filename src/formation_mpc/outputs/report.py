"""The one-command reproduction: the paper's grid, its tables beside ours, its findings checked.

:func:`reproduce` runs both strategies on the three paths, writes one folder
per run (as ``run --out`` does), ``summary.csv``, ``comparison.md``, the
per-run figures and animations, the two grid figures (the paper's Figs. 2
and 3) and, last, ``report.md``.

:func:`paper_findings` is the checklist of the paper's comparative claims,
computed from run metrics only; it is pure and does no I/O.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formation_mpc.experiments.paper_results import PAPER_DEVIATION_M, PAPER_TIME_TO_GOAL_S

PAPER_STRATEGIES = ("single", "dual")
PAPER_PATH_ORDER = ("straight", "turn", "curved")
STRATEGY_NAMES = {
    "single": "Single leader",
    "dual": "Dual leader",
    "hybrid": "Hybrid",
    "dual-full": "Dual leader, full coupling",
}


@dataclass(frozen=True)
class Finding:
    """One of the paper's claims on one path, checked against a set of runs.

    Attributes
    ----------
    key : str
        ``"a"`` .. ``"d"``: which claim (see :func:`paper_findings`).
    path : str
        Path the claim is about.
    claim : str
        The claim in words.
    reproduced : bool
        Whether our numbers show it.
    evidence : str
        The two numbers compared (or why the comparison could not be made).
    """

    key: str
    path: str
    claim: str
    reproduced: bool
    evidence: str


@dataclass(frozen=True)
class _Claim:
    key: str
    paths: tuple[str, ...]
    metric: str
    smaller: str  # the strategy that should have the smaller value
    claim: str
    unit: str
    digits: int


def _claims() -> tuple[_Claim, ...]:
    return (
        _Claim("a", PAPER_PATH_ORDER, "time_to_goal_s", "single",
               "single leader reaches the goal sooner (Table II)", "s", 2),
        _Claim("b", PAPER_PATH_ORDER, "formation_deviation_mean_m", "dual",
               "dual leader has the lower mean formation deviation (Table III)", "m", 4),
        _Claim("c", ("straight", "curved"), "formation_deviation_max_m", "dual",
               "dual leader has the lower max formation deviation (Table III)", "m", 4),
        _Claim("d", ("turn",), "formation_deviation_max_m", "single",
               "dual leader has the higher max formation deviation (Table III)", "m", 4),
    )


def _value_text(value: float | None, unit: str, digits: int) -> str:
    return "not reached" if value is None else f"{value:.{digits}f} {unit}"


def _check(
    claim: _Claim,
    path: str,
    single: dict[str, Any] | None,
    dual: dict[str, Any] | None,
    resolution: float,
) -> Finding:
    if single is None or dual is None:
        missing = " and ".join(s for s, m in (("single", single), ("dual", dual)) if m is None)
        return Finding(claim.key, path, claim.claim, False, f"no {missing} run on this path")
    a, b = single.get(claim.metric), dual.get(claim.metric)
    evidence = (
        f"single {_value_text(a, claim.unit, claim.digits)}, dual {_value_text(b, claim.unit, claim.digits)}"
    )
    if claim.metric == "time_to_goal_s":
        # a run that never reached the goal is slower than one that did
        a_val = float("inf") if a is None else float(a)
        b_val = float("inf") if b is None else float(b)
    else:
        if a is None or b is None:
            return Finding(claim.key, path, claim.claim, False, evidence + " (missing metric)")
        a_val, b_val = float(a), float(b)
    small, large = (a_val, b_val) if claim.smaller == "single" else (b_val, a_val)
    reproduced = bool(large - small > resolution) if large != float("inf") else small != float("inf")
    if not reproduced and abs(large - small) <= resolution:
        evidence += f" (equal within {resolution:g} {claim.unit})"
    return Finding(claim.key, path, claim.claim, reproduced, evidence)


def paper_findings(
    metrics_list: Iterable[dict[str, Any]],
    time_resolution_s: float = 1e-6,
    deviation_resolution_m: float = 1e-4,
) -> list[Finding]:
    """Check the paper's comparative findings on run metrics, one finding per path.

    (a) single leader reaches the goal sooner on each of straight, turn and
    curved (Table II); (b) dual leader has the lower mean deviation on each
    path; (c) dual leader has the lower max deviation on straight and curved
    and (d) the higher max deviation on the turn (Table III).

    A claim is reproduced only when the expected order holds by more than
    the resolution: a tie (a difference within it) does not reproduce it. A
    run that did not reach its goal counts as infinitely slow (two such runs
    tie); a claim is not reproduced when either run is missing.

    Parameters
    ----------
    metrics_list : iterable of dict
        Run metrics with at least ``strategy``, ``path``, ``time_to_goal_s``
        (s or None), ``formation_deviation_mean_m`` and
        ``formation_deviation_max_m`` (m). When a (strategy, path) appears
        more than once, the last one counts.
    time_resolution_s : float
        Times to goal closer than this are equal (s).
    deviation_resolution_m : float
        Deviations closer than this are equal (m); the default is the
        precision the paper prints in Table III.

    Returns
    -------
    list of Finding
        Nine findings, in the order a(straight, turn, curved), b(...), c(straight, curved), d(turn).
    """
    by_key = {(m["strategy"], m["path"]): m for m in metrics_list}
    out = []
    for claim in _claims():
        for path in claim.paths:
            resolution = time_resolution_s if claim.metric == "time_to_goal_s" else deviation_resolution_m
            out.append(
                _check(claim, path, by_key.get(("single", path)), by_key.get(("dual", path)), resolution)
            )
    return out


def paper_metrics() -> list[dict[str, Any]]:
    """The paper's Tables II and III as metrics dicts (the input of :func:`paper_findings`)."""
    return [
        {
            "strategy": strategy,
            "path": path,
            "time_to_goal_s": PAPER_TIME_TO_GOAL_S[(strategy, path)],
            "formation_deviation_mean_m": PAPER_DEVIATION_M[(strategy, path)][0],
            "formation_deviation_max_m": PAPER_DEVIATION_M[(strategy, path)][1],
        }
        for strategy in PAPER_STRATEGIES
        for path in PAPER_PATH_ORDER
    ]


# -- Markdown --------------------------------------------------------------------------------------------

def _num(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _diff(ours: float | None, paper: float | None, digits: int) -> str:
    return "n/a" if ours is None or paper is None else f"{ours - paper:+.{digits}f}"


def tables_markdown(metrics_list: Sequence[dict[str, Any]]) -> str:
    """Tables II and III: ours, the paper's and the difference, one row per run."""
    lines = [
        "### Table II: time to reach the goal (s)",
        "",
        "| configuration | path | ours | paper | difference | our outcome |",
        "|---|---|---:|---:|---:|---|",
    ]
    for m in metrics_list:
        key = (m["strategy"], m["path"])
        ours, paper = m.get("time_to_goal_s"), PAPER_TIME_TO_GOAL_S.get(key)
        name = STRATEGY_NAMES.get(m["strategy"], m["strategy"])
        lines.append(
            f"| {name} | {m['path']} | {_num(ours, 2)} | {_num(paper, 1)} | {_diff(ours, paper, 2)} | "
            f"{m.get('outcome', 'n/a')} |"
        )
    lines += [
        "",
        "### Table III: formation deviation from the nominal distance (m)",
        "",
        "| configuration | path | mean, ours | mean, paper | mean, difference "
        "| max, ours | max, paper | max, difference |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for m in metrics_list:
        paper = PAPER_DEVIATION_M.get((m["strategy"], m["path"]), (None, None))
        mean, peak = m.get("formation_deviation_mean_m"), m.get("formation_deviation_max_m")
        name = STRATEGY_NAMES.get(m["strategy"], m["strategy"])
        lines.append(
            f"| {name} | {m['path']} | {_num(mean, 4)} | {_num(paper[0], 4)} | {_diff(mean, paper[0], 4)} | "
            f"{_num(peak, 4)} | {_num(paper[1], 4)} | {_diff(peak, paper[1], 4)} |"
        )
    return "\n".join(lines) + "\n"


def findings_markdown(ours: Sequence[Finding], paper: Sequence[Finding] | None = None) -> str:
    """The checklist: one line per finding, ``[x]`` where our numbers reproduce it."""
    paper_by = {(f.key, f.path): f for f in (paper or [])}
    done = sum(f.reproduced for f in ours)
    lines = [f"{done} of {len(ours)} findings reproduced.", ""]
    for f in ours:
        mark = "x" if f.reproduced else " "
        verdict = "**reproduced**" if f.reproduced else "**not reproduced**"
        line = f"- [{mark}] ({f.key}) {f.path}: {f.claim}: {verdict}; ours: {f.evidence}"
        p = paper_by.get((f.key, f.path))
        if p is not None:
            line += f"; paper: {p.evidence}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def _finding_label(f: Finding) -> str:
    return f"({f.key}) {f.path}"


def columns_markdown(columns: Sequence[tuple[str, Sequence[dict[str, Any]]]]) -> str:
    """The paper beside other sets of runs: Tables II and III and the findings, one column each.

    Parameters
    ----------
    columns : sequence of (label, metrics list)
        Each column's label (e.g. ``"paper-scripts"``, ``"default"``) and its run metrics.
    """
    labels = ["paper", *(label for label, _ in columns)]
    by_column = [{(m["strategy"], m["path"]): m for m in metrics} for _, metrics in columns]
    head = "| configuration | path | quantity | " + " | ".join(labels) + " |"
    rule = "|---|---|---|" + "---:|" * len(labels)
    lines = ["### Time to goal and formation deviation", "", head, rule]
    quantities = (
        ("time to goal (s)", "time_to_goal_s", 2, PAPER_TIME_TO_GOAL_S),
        ("mean deviation (m)", "formation_deviation_mean_m", 4, None),
        ("max deviation (m)", "formation_deviation_max_m", 4, None),
        ("min pair distance (m)", "min_pair_distance_m", 4, None),
    )
    for strategy in PAPER_STRATEGIES:
        for path in PAPER_PATH_ORDER:
            name = STRATEGY_NAMES.get(strategy, strategy)
            for text, key, digits, _ in quantities:
                paper = {
                    "time_to_goal_s": PAPER_TIME_TO_GOAL_S.get((strategy, path)),
                    "formation_deviation_mean_m": PAPER_DEVIATION_M.get((strategy, path), (None, None))[0],
                    "formation_deviation_max_m": PAPER_DEVIATION_M.get((strategy, path), (None, None))[1],
                }.get(key)
                cells = [_num(paper, digits)]
                for runs in by_column:
                    m = runs.get((strategy, path))
                    cells.append("not run" if m is None else _num(m.get(key), digits))
                lines.append(f"| {name} | {path} | {text} | " + " | ".join(cells) + " |")
    findings = [paper_findings(paper_metrics())] + [paper_findings(metrics) for _, metrics in columns]
    lines += ["", "### The paper's findings", "", "| finding | claim | " + " | ".join(labels) + " |",
              "|---|---|" + "---|" * len(labels)]
    for n, f in enumerate(findings[0]):
        cells = ["yes" if column[n].reproduced else "no" for column in findings]
        lines.append(f"| {_finding_label(f)} | {f.claim} | " + " | ".join(cells) + " |")
    counts = [f"{sum(x.reproduced for x in column)} of {len(column)}" for column in findings]
    lines.append("| **held** | | " + " | ".join(counts) + " |")
    return "\n".join(lines) + "\n"


@dataclass
class ReproductionFiles:
    """What :func:`reproduce` wrote, relative to its output folder."""

    run_dirs: dict[tuple[str, str], str] = field(default_factory=dict)
    run_figures: dict[tuple[str, str], str] = field(default_factory=dict)
    animations: dict[tuple[str, str], str] = field(default_factory=dict)
    grid_figures: dict[str, str] = field(default_factory=dict)


def report_markdown(
    metrics_list: Sequence[dict[str, Any]],
    files: ReproductionFiles,
    wall_time_s: float | None = None,
    notes: Sequence[str] = (),
    columns: Sequence[tuple[str, Sequence[dict[str, Any]]]] = (),
    title: str = "ours",
) -> str:
    """The whole ``report.md``: tables, findings, figures and per-run files.

    ``columns`` (label, metrics) adds a section with the paper, these runs
    (labelled ``title``) and each column side by side (:func:`columns_markdown`).
    """
    from formation_mpc import __version__

    ours = paper_findings(metrics_list)
    paper = paper_findings(paper_metrics())
    lines = [
        "# Reproduction of the paper's experiments",
        "",
        "Decentralized MPC of four robots carrying a payload in a 0.5 m square formation: "
        "single leader and dual leader on the straight, turn and curved paths "
        f"(formation-mpc {__version__}).",
        "",
        "Our time to goal is when every robot is within the goal tolerance of its own path end and "
        "slower than the stop speed (`goal` in `config.toml`); the paper does not define it. The "
        "formation deviation is `| d_ij - 0.5 m |` over the four side pairs and every step, as in Table III.",
    ]
    if wall_time_s is not None:
        lines += ["", f"Simulated, plotted and animated in {wall_time_s:.1f} s of wall time."]
    for note in notes:
        lines += ["", note]
    if columns:
        ordered = sorted([(title, metrics_list), *columns], key=lambda c: c[0] == "default")
        lines += ["", "## The paper, its authors' scripts and the equations side by side", "",
                  "Columns: the paper's Tables II and III; each set of runs of this report "
                  "(`paper-scripts`: the authors' published scripts as settings, "
                  "`formation-mpc presets`; `default`: the paper's equations as written). "
                  "docs/fidelity.md explains which mechanism moves which number.", "",
                  columns_markdown(ordered)]
    which = [f"The runs below: `{title}`.", ""] if columns else []
    lines += ["", "## Tables", "", *which, tables_markdown(metrics_list), "## The paper's findings", "",
              findings_markdown(ours, paper)]
    if files.grid_figures:
        lines += ["## Figures", ""]
        for strategy, rel in files.grid_figures.items():
            name = STRATEGY_NAMES.get(strategy, strategy)
            lines += [
                f"### {name} (like the paper's Fig. {2 if strategy == 'single' else 3})",
                "",
                f"![{name}: tracking, speed and formation on the straight, turn and curved paths]({rel})",
                "",
            ]
    lines += ["## Runs", "", "| configuration | path | outcome | folder | figure | animation |",
              "|---|---|---|---|---|---|"]
    for m in metrics_list:
        key = (m["strategy"], m["path"])
        name = STRATEGY_NAMES.get(m["strategy"], m["strategy"])
        folder = files.run_dirs.get(key)
        figure = files.run_figures.get(key)
        animation = files.animations.get(key)
        lines.append(
            f"| {name} | {m['path']} | {m.get('outcome', 'n/a')} | "
            f"{f'[{folder}/]({folder}/)' if folder else '-'} | "
            f"{f'[figure]({figure})' if figure else '-'} | "
            f"{f'[animation]({animation})' if animation else '-'} |"
        )
    return "\n".join(lines) + "\n"


# -- the whole reproduction -------------------------------------------------------------------------------

def reproduce(
    out_dir: str | Path,
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    plot: bool = True,
    animate: bool = True,
    frame_dt_s: float = 0.1,
    strategies: Sequence[str] = PAPER_STRATEGIES,
    paths: Sequence[str] = PAPER_PATH_ORDER,
    echo: Callable[[str], None] | None = None,
    preset: str | None = None,
    beside: Sequence[str] = (),
) -> tuple[str, list[Any], list[Finding]]:
    """Run the paper's grid and write the report with its figures and animations.

    Parameters
    ----------
    out_dir : str or Path
        Output folder; ``report.md`` is written last.
    config_file, overrides, backend, duration_s
        As for :func:`formation_mpc.experiments.compare.run_grid`.
    plot : bool
        Write each run's ``figure.png`` and the grid figures ``fig_<strategy>.png``.
    animate : bool
        Write each run's ``animation.gif``.
    frame_dt_s : float
        Simulated time between animation frames (s).
    strategies, paths : sequence of str
        The grid (the paper's by default).
    echo : callable, optional
        Receives one progress line per finished run, figure and animation.
    preset : str, optional
        Base settings of the runs (a preset name, e.g. ``"paper-scripts"``);
        Table I when omitted.
    beside : sequence of str
        Further sets of runs for the side-by-side section, metrics only (no
        folders, figures or animations): preset names, or ``"default"`` for
        the paper's equations (Table I). They get ``duration_s`` but not
        ``config_file`` or ``overrides``.

    Returns
    -------
    (str, list of RunResult, list of Finding)
        The report's Markdown, the runs, and the checked findings.
    """
    from formation_mpc.experiments.compare import run_grid, write_comparison
    from formation_mpc.outputs.io import write_atomic

    say = echo or (lambda _line: None)
    out = Path(out_dir)
    if plot or animate:
        from formation_mpc.outputs.plots import require_matplotlib

        require_matplotlib()
    if animate:
        from formation_mpc.outputs.animation import frame_stride

        frame_stride(1.0, frame_dt_s)  # validate before simulating
    start = time.perf_counter()
    total = len(strategies) * len(paths)
    done = [0]

    def on_run(m: dict[str, Any]) -> None:
        done[0] += 1
        ttg = m.get("time_to_goal_s")
        reached = f"goal in {ttg:.2f} s" if ttg is not None else m.get("outcome", "")
        say(
            f"[{done[0]}/{total}] {m['strategy']} {m['path']}: {reached}, deviation mean "
            f"{m['formation_deviation_mean_m']:.4f} m, max {m['formation_deviation_max_m']:.4f} m "
            f"({m['wall_time_s']:.1f} s)"
        )

    results = run_grid(
        list(strategies), list(paths), config_file=config_file, overrides=overrides, backend=backend,
        duration_s=duration_s, progress=on_run, preset=preset,
    )
    columns = []
    for label in beside:
        say(f"runs of {label} for the side-by-side columns")
        runs = run_grid(
            list(strategies), list(paths), backend=backend, duration_s=duration_s,
            preset=None if label == "default" else label,
        )
        columns.append((label, [r.metrics for r in runs]))
    write_comparison(results, out)
    files = ReproductionFiles()
    for r in results:
        key = (r.metrics["strategy"], r.metrics["path"])
        files.run_dirs[key] = f"{key[0]}_{key[1]}"
    if plot:
        from formation_mpc.outputs.plots import grid_figure, run_figure, save_figure

        for r in results:
            key = (r.metrics["strategy"], r.metrics["path"])
            rel = f"{files.run_dirs[key]}/figure.png"
            save_figure(run_figure(r.scenario, r.log, r.metrics), out / rel)
            files.run_figures[key] = rel
        for strategy in strategies:
            runs = [(r.scenario, r.log) for r in results if r.metrics["strategy"] == strategy]
            name = STRATEGY_NAMES.get(strategy, strategy)
            rel = f"fig_{strategy}.png"
            save_figure(grid_figure(runs, title=f"{name}: trajectory tracking, speed profiles, formation"),
                        out / rel)
            files.grid_figures[strategy] = rel
            say(f"figure {rel}")
    if animate:
        from formation_mpc.outputs.animation import write_animation

        for n, r in enumerate(results, start=1):
            key = (r.metrics["strategy"], r.metrics["path"])
            rel = f"{files.run_dirs[key]}/animation.gif"
            t0 = time.perf_counter()
            frames = write_animation(r.scenario, r.log, out / rel, frame_dt_s=frame_dt_s)
            files.animations[key] = rel
            say(f"[{n}/{total}] animation {rel}: {frames} frames ({time.perf_counter() - t0:.1f} s)")
    notes = []
    if duration_s is not None:
        notes.append(f"Every run was capped at {duration_s:g} s of simulated time (`--duration`).")
    if overrides:
        notes.append("Settings changed from the paper's: " + ", ".join(f"`{o}`" for o in overrides) + ".")
    if config_file is not None:
        notes.append(f"Settings read from `{config_file}`.")
    if preset is not None:
        notes.append(f"Settings of preset `{preset}` (`formation-mpc presets`).")
    markdown = report_markdown(
        [r.metrics for r in results], files, wall_time_s=time.perf_counter() - start, notes=notes,
        columns=columns, title=preset or "default",
    )
    write_atomic(out / "report.md", markdown)
    say(f"wrote {out / 'report.md'}")
    return markdown, results, paper_findings([r.metrics for r in results])
