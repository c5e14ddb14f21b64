"""Which of the authors' mechanisms moves which of the paper's findings: the ablation.

Start from the ``paper-scripts`` preset (the authors' scripts as settings)
and switch one mechanism back to the equations' version (the value of
:func:`~formation_mpc.settings.schema.paper_config`), and the reverse: start
from the default and switch one mechanism on. Every run of the grid (both
strategies on the three paths) is made for each variant; the findings are
checked with :func:`formation_mpc.outputs.report.paper_findings`.

:data:`MECHANISMS` covers every setting in which the preset differs from the
default (a test checks it), so reverting all of them gives the default back.
``docs/make_fidelity.py`` runs it and writes ``docs/fidelity_table.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

from formation_mpc.outputs.report import PAPER_PATH_ORDER, PAPER_STRATEGIES, paper_findings, paper_metrics
from formation_mpc.settings.schema import Settings, paper_config

PRESET = "paper-scripts"


@dataclass(frozen=True)
class Mechanism:
    """One of the authors' mechanisms: the settings that express it.

    Attributes
    ----------
    key : str
        Short name, used in row ids (``S-key``, ``D+key``).
    fields : tuple of str
        ``"section.field"`` names switched together.
    what : str
        What the scripts do, in a few words.
    """

    key: str
    fields: tuple[str, ...]
    what: str


MECHANISMS: tuple[Mechanism, ...] = (
    Mechanism("sampling", ("path.sampling",), "spline sampled every 0.1 of its parameter, not of arc length"),
    Mechanism("lookahead", ("strategy.lookahead_speed", "strategy.lookahead_max_samples"),
              "references spaced by the measured speed, at most 2 (single) / 5 (dual) samples ahead"),
    Mechanism("unlock", ("strategy.unlock_rule",), "one unlock limit: leader's nearest - 4, signed shift"),
    Mechanism("graph", ("strategy.single_graph", "strategy.peer_coupling"),
              "single: 3 follows 1, 1 unlocked by 0; dual: front pair on x and y with heading"),
    Mechanism("peer-prediction", ("strategy.peer_prediction",),
              "dual: robot 0 reads robot 1's last prediction unshifted"),
    Mechanism("speed-adjust", ("strategy.speed_adjust",),
              "single: speed matching with the script's sign; dual: none"),
    Mechanism("speed-profile", ("speed.profile", "speed.max_decel"),
              "one profile for all, k / (1 - 0.354 k), reversed taper, no braking limit"),
    Mechanism("reference-speed", ("speed.reference_floor", "speed.leader_floor", "speed.end_zero_samples"),
              "reference speed 0 over the last 5 samples; dual floors 1.0 and 2.5 m/s (front)"),
    Mechanism("offset-paths", ("formation.offset_paths",),
              "every path to the centerline's end; dual: rear paths shifted back along the path"),
    Mechanism("formation-geometry",
              ("formation.offset_yaw", "formation.relax_curvature", "formation.heading_target"),
              "offsets turned by own reference yaw, curvature from reference yaws, heading to own reference"),
    Mechanism("heading-term", ("weights.heading",), "extra 1000 (theta - theta_ref)^2"),
    Mechanism("terminal-stage", ("weights.terminal_stage",), "stage rows on x_1 .. x_{T-1} only"),
    Mechanism("jerk", ("weights.jerk",), "jerk penalty 500 (single) / 100 (dual)"),
    Mechanism("rate-from-applied", ("weights.rate_from_applied",),
              "no rate cost or yaw-rate-change bound against the applied input"),
    Mechanism("no-r", ("weights.r",), "R unused"),
    Mechanism("linearization", ("mpc.linearization",), "linearized at v = 0 beyond the first step, C = 0"),
    Mechanism("linear-prediction", ("mpc.prediction",), "shares the QP's linear prediction"),
    Mechanism("v-min", ("limits.v_min",), "v >= -5 m/s"),
    Mechanism("goal", ("goal.tolerance",), "goal: stopped within 3 m of the end"),
    Mechanism("safety-layer", ("safety.avoidance", "safety.filter", "safety.stop_on_contact"),
              "point robots: no separation constraints, no safety filter, no stop on contact"),
)

# Dual-Leader.py as published, where it differs from Table I (its first lines and its cost)
PUBLISHED_DUAL = {
    "limits.a_max": 7.0, "limits.omega_max": 3.141592653589793, "limits.domega_max": 10.0,
    "weights.formation_x": 12000.0, "weights.formation_theta": 1.0,
}


# The authors' scripts themselves, run headless (a natural spline planner supplied, the course chosen;
# the dual script with Table I's values put in), as measured outside this project: time to goal (s),
# mean and max deviation (m), smallest pair distance (m) where it was reported.
SCRIPTS_REPORTED: dict[tuple[str, str], tuple[float, float, float, float | None]] = {
    ("single", "straight"): (12.45, 0.0437, 0.2238, None),
    ("single", "turn"): (15.20, 0.0630, 0.3181, None),
    ("single", "curved"): (15.75, 0.1048, 0.4915, 0.0085),
    ("dual", "straight"): (22.95, 0.0367, 0.0921, None),
    ("dual", "turn"): (19.75, 0.0681, 0.4557, None),
    ("dual", "curved"): (23.10, 0.0577, 0.1354, None),
}


def _get(settings: Settings, name: str) -> Any:
    section, key = name.split(".")
    return getattr(getattr(settings, section), key)


def with_fields(settings: Settings, values: dict[str, Any]) -> Settings:
    """``settings`` with the ``"section.field"`` values replaced (no validation beyond the dataclasses)."""
    out = settings
    for name, value in values.items():
        section, key = name.split(".")
        out = replace(out, **{section: replace(getattr(out, section), **{key: value})})
    return out


def differing_fields(a: Settings, b: Settings) -> list[str]:
    """``"section.field"`` names whose values differ between ``a`` and ``b``."""
    out = []
    for section in a.__dataclass_fields__:
        sa, sb = getattr(a, section), getattr(b, section)
        out += [f"{section}.{k}" for k in sa.__dataclass_fields__ if getattr(sa, k) != getattr(sb, k)]
    return out


def _swap(base: Settings, source: Settings, names: Iterable[str]) -> Settings:
    """``base`` with the fields ``names`` taken from ``source``."""
    return with_fields(base, {f: _get(source, f) for f in names})


@dataclass(frozen=True)
class Variant:
    """One row of the ablation: its id, what it is, and settings per strategy."""

    row: str
    label: str
    settings: dict[str, Settings]


def variants(preset_settings: Callable[[str, str], Settings] | None = None) -> list[Variant]:
    """The rows: the preset, the default, each mechanism off and on, the published dual script."""
    if preset_settings is None:
        from formation_mpc.settings.presets import preset_settings as load

        preset_settings = load
    scripts = {s: preset_settings(PRESET, s) for s in PAPER_STRATEGIES}
    default = {s: paper_config(s) for s in PAPER_STRATEGIES}
    rows = [Variant("S0", "paper-scripts", scripts), Variant("D0", "default (the equations)", default)]
    for m in MECHANISMS:
        off = {s: _swap(scripts[s], default[s], m.fields) for s in PAPER_STRATEGIES}
        on = {s: _swap(default[s], scripts[s], m.fields) for s in PAPER_STRATEGIES}
        rows.append(Variant(f"S-{m.key}", f"paper-scripts without {m.key}", off))
        rows.append(Variant(f"D+{m.key}", f"default with {m.key}", on))
    published = dict(scripts)
    published["dual"] = with_fields(scripts["dual"], PUBLISHED_DUAL)
    label = "paper-scripts, dual with the published script's own values"
    rows.append(Variant("S+published-dual", label, published))
    return rows


def _run(task: tuple[Settings, str]) -> dict[str, Any]:
    from formation_mpc.api import simulate

    settings, path = task
    m = simulate(settings=settings, path=path).metrics
    keys = (
        "time_to_goal_s", "goal_reached_s", "formation_deviation_mean_m", "formation_deviation_max_m",
        "min_pair_distance_m",
    )
    return {"strategy": settings.strategy.name, "path": path, **{k: m[k] for k in keys}}


def run_ablation(
    rows: Iterable[Variant], workers: int = 1, progress: Callable[[str], None] | None = None
) -> dict[str, list[dict[str, Any]]]:
    """Metrics of every row's grid; a run whose settings equal an earlier one's is made once."""
    rows = list(rows)
    tasks: dict[tuple[Settings, str], None] = {}
    for v in rows:
        for s in PAPER_STRATEGIES:
            for p in PAPER_PATH_ORDER:
                tasks[(v.settings[s], p)] = None
    keys = list(tasks)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for n, (key, metrics) in enumerate(zip(keys, pool.map(_run, keys), strict=True), start=1):
            tasks[key] = metrics
            if progress is not None:
                progress(f"{n}/{len(keys)} {metrics['strategy']} {metrics['path']}")
    return {
        v.row: [tasks[(v.settings[s], p)] for s in PAPER_STRATEGIES for p in PAPER_PATH_ORDER] for v in rows
    }


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def ablation_markdown(rows: list[Variant], results: dict[str, list[dict[str, Any]]]) -> str:
    """The tables of ``docs/fidelity_table.md``: findings per row, then every number."""
    findings_paper = paper_findings(paper_metrics())
    short = [f"{f.key}-{f.path[0]}" for f in findings_paper]
    bases = {
        start: {f"{f.key}-{f.path[0]}": f.reproduced for f in paper_findings(results[f"{start}0"])}
        for start in ("S", "D")
    }
    lines = [
        "| row | configuration | held | " + " | ".join(short) + " | changed (S: against S0, D: D0) |",
        "|---|---|---:|" + "---|" * len(short) + "---|",
        "| P | the paper | 9 | " + " | ".join("x" for _ in short) + " | |",
    ]
    reported = [
        {"strategy": s, "path": p, "time_to_goal_s": v[0], "formation_deviation_mean_m": v[1],
         "formation_deviation_max_m": v[2]}
        for (s, p), v in SCRIPTS_REPORTED.items()
    ]
    marks = {f"{f.key}-{f.path[0]}": f.reproduced for f in paper_findings(reported)}
    lines.append(
        f"| R | the authors' scripts, reported | {sum(marks.values())} | "
        + " | ".join("x" if marks[k] else "." for k in short) + " | |"
    )
    for v in rows:
        found = paper_findings(results[v.row])
        marks = {f"{f.key}-{f.path[0]}": f.reproduced for f in found}
        base = bases[v.row[0]]
        changed = [("+" if marks[k] else "-") + k for k in short if marks[k] != base[k]]
        lines.append(
            f"| {v.row} | {v.label} | {sum(marks.values())} | "
            + " | ".join("x" if marks[k] else "." for k in short) + f" | {' '.join(changed)} |"
        )
    cols = [f"{s[0]}-{p}" for s in PAPER_STRATEGIES for p in PAPER_PATH_ORDER]
    paper = {(m["strategy"], m["path"]): m for m in paper_metrics()}
    sections = (
        ("Time to goal (s)", "time_to_goal_s", 2),
        ("Mean formation deviation (m)", "formation_deviation_mean_m", 4),
        ("Max formation deviation (m)", "formation_deviation_max_m", 4),
        ("Smallest centre-to-centre distance of any pair (m)", "min_pair_distance_m", 4),
    )
    sections_keys = [k for _, k, _ in sections]
    for title, key, digits in sections:
        lines += ["", f"### {title}", "", "| row | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        if key in paper[("single", "straight")]:
            cells = [_cell(paper[(s, p)][key], digits) for s in PAPER_STRATEGIES for p in PAPER_PATH_ORDER]
            lines.append("| P | " + " | ".join(cells) + " |")
        column = sections_keys.index(key)
        grid = [(s, p) for s in PAPER_STRATEGIES for p in PAPER_PATH_ORDER]
        cells = [_cell(SCRIPTS_REPORTED[k][column], digits) for k in grid]
        lines.append("| R | " + " | ".join(cells) + " |")
        for v in rows:
            lines.append(f"| {v.row} | " + " | ".join(_cell(m[key], digits) for m in results[v.row]) + " |")
    return "\n".join(lines) + "\n"
