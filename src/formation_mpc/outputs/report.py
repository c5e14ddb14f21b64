"""The reproduction report: the paper's tables beside ours, its findings checked.

The Markdown of ``report.md`` built from run metrics;
:func:`formation_mpc.experiments.reproduce.reproduce` runs the grid and
writes it with the figures and animations.

:func:`paper_findings` is the checklist of the paper's comparative claims,
computed from run metrics only; it is pure and does no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from formation_mpc.outputs.paper_results import PAPER_DEVIATION_M, PAPER_TIME_TO_GOAL_S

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


def goal_time(m: dict[str, Any]) -> float | None:
    """When the run reached its goal (s): ``time_to_goal_s``, else ``goal_reached_s`` (None if never).

    ``goal_reached_s`` is set for a run that went on through a contact
    (``safety.stop_on_contact = false``) and reached its goal: outcome
    ``collision``, shown beside the time wherever it is used.
    """
    ttg = m.get("time_to_goal_s")
    return ttg if ttg is not None else m.get("goal_reached_s")


def _metric(m: dict[str, Any], metric: str) -> Any:
    return goal_time(m) if metric == "time_to_goal_s" else m.get(metric)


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
    a, b = _metric(single, claim.metric), _metric(dual, claim.metric)

    def shown(value: float | None, m: dict[str, Any]) -> str:
        text = _value_text(value, claim.unit, claim.digits)
        outcome = m.get("outcome", "goal")
        return text if value is None or outcome == "goal" else f"{text} ({outcome})"

    evidence = f"single {shown(a, single)}, dual {shown(b, dual)}"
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
        "| configuration | path | ours | paper | difference | our outcome | min clearance (m) |",
        "|---|---|---:|---:|---:|---|---:|",
    ]
    for m in metrics_list:
        key = (m["strategy"], m["path"])
        ours, paper = goal_time(m), PAPER_TIME_TO_GOAL_S.get(key)
        name = STRATEGY_NAMES.get(m["strategy"], m["strategy"])
        lines.append(
            f"| {name} | {m['path']} | {_num(ours, 2)} | {_num(paper, 1)} | {_diff(ours, paper, 2)} | "
            f"{m.get('outcome', 'n/a')} | {_num(m.get('min_clearance_m'), 4)} |"
        )
    lines += [
        "",
        "A time beside the outcome `collision` is when a run that went on through a contact "
        "(`safety.stop_on_contact = false`) reached its goal (`goal_reached_s`): bodies touched, "
        "so it is no success; a negative clearance is the bodies' overlap.",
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
    lines = ["### Time to goal and formation deviation", "",
             "A time of a run whose outcome is `collision` is when it reached its goal after its bodies "
             "touched (`goal_reached_s`, `safety.stop_on_contact = false`): no success; the minimum "
             "clearance is surface to surface, negative where bodies overlap.", "", head, rule]
    quantities = (
        ("time to goal (s)", "time_to_goal_s", 2, PAPER_TIME_TO_GOAL_S),
        ("mean deviation (m)", "formation_deviation_mean_m", 4, None),
        ("max deviation (m)", "formation_deviation_max_m", 4, None),
        ("min pair distance (m)", "min_pair_distance_m", 4, None),
        ("min clearance (m)", "min_clearance_m", 4, None),
        ("outcome", "outcome", 0, None),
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
                    if m is None:
                        cells.append("not run")
                    elif key == "outcome":
                        cells.append(str(m.get(key, "n/a")))
                    else:
                        cells.append(_num(_metric(m, key), digits))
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
