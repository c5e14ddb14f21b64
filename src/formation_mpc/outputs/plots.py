"""Figures of a run: trajectory tracking, speed profiles, formation maintenance.

Import this module only when a figure is asked for: it needs matplotlib (the
``plot`` extra). Figures are made as :class:`matplotlib.figure.Figure` on an
Agg canvas, never through ``pyplot``, so nothing here depends on or changes a
global backend and every figure works headless.

Every plotted line carries a ``gid`` naming what it shows (``"robot-0-path"``,
``"robot-0-speed"``, ``"pair-0-1-distance"``, ...), so a caller or a test can
get the data of a figure back from its axes.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.outputs.report import STRATEGY_NAMES

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from formation_mpc.sim.simulation import RunLog
    from formation_mpc.world.formation import Formation
    from formation_mpc.world.scenarios import Scenario

STRATEGY_TITLES = STRATEGY_NAMES


def require_matplotlib() -> None:
    """Raise :class:`InputError` with the install hint when matplotlib or pillow is missing."""
    try:
        import matplotlib  # noqa: F401
        import PIL  # noqa: F401
    except ImportError:
        raise InputError(
            'figures and animations need the plot extra: pip install "formation-mpc[plot]"'
        ) from None


def new_figure(width_in: float, height_in: float, dpi: float = 100.0) -> Figure:
    """A figure of ``width_in`` x ``height_in`` inches on its own Agg canvas."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def write_bytes_atomic(path: FilePath, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    The temporary file is created with the usual permissions (the umask
    applies), so the result is readable like any other written file.
    """
    path = FilePath(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_figure(fig: Figure, path: str | FilePath, dpi: float | None = None) -> FilePath:
    """Save ``fig`` as PNG at ``path`` (atomically); returns the path."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi if dpi is not None else fig.dpi)
    path = FilePath(path)
    write_bytes_atomic(path, buffer.getvalue())
    return path


def robot_color(i: int) -> str:
    """Colour of robot ``i`` in every figure (matplotlib's tab10 cycle)."""
    return f"C{i % 10}"


def payload_outline(formation: Formation) -> np.ndarray:
    """Robot indices around the payload, counter-clockwise in the path frame.

    The payload is drawn as the polygon of the robots on the convex hull of
    the nominal offsets (every robot for the paper's square).
    """
    offsets = np.asarray(formation.offsets, dtype=float)
    if offsets.shape[0] >= 3:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return np.asarray(ConvexHull(offsets).vertices, dtype=int)
        except QhullError:  # collinear robots: order along the line
            pass
    centre = offsets.mean(axis=0)
    return np.argsort(np.arctan2(offsets[:, 1] - centre[1], offsets[:, 0] - centre[0]))


def pair_label(i: int, j: int) -> str:
    """Legend label of the robot pair ``(i, j)``."""
    return f"robots {i}-{j}"


def snapshot_indices(t: np.ndarray, every_s: float) -> np.ndarray:
    """Indices of ``t`` (s) nearest to ``0, every_s, 2 every_s, ...``, and the last one."""
    if every_s <= 0:
        raise InputError(f"snapshot_every_s: expected a positive time (s), got {every_s}")
    marks = np.arange(0.0, float(t[-1]) + 1e-9, every_s)
    idx = np.searchsorted(t, marks - 1e-9)
    idx = np.clip(idx, 0, t.size - 1)
    return np.unique(np.append(idx, t.size - 1))


# -- the three panels ----------------------------------------------------------------------------------


def draw_tracking(
    ax: Axes,
    scenario: Scenario,
    log: RunLog,
    snapshot_every_s: float = 2.0,
    legend: bool = True,
) -> None:
    """Plan view: centerline, offset paths, robot paths and formation snapshots.

    Parameters
    ----------
    ax : Axes
        Where to draw.
    scenario : Scenario
        The run's paths and formation.
    log : RunLog
        The run.
    snapshot_every_s : float
        Time between formation snapshots (s); the payload is drawn as the
        polygon of the robots at each snapshot.
    legend : bool
        Whether to add a legend.
    """
    from matplotlib.patches import Polygon

    centre = scenario.centerline
    ax.plot(centre.x, centre.y, color="0.15", lw=1.2, ls=(0, (6, 2, 1, 2)), label="centerline",
            gid="centerline")
    for i, track in enumerate(scenario.tracks):
        ax.plot(
            track.path.x, track.path.y, color=robot_color(i), lw=0.9, ls="--", alpha=0.55,
            label="offset paths" if i == 0 else None, gid=f"robot-{i}-offset-path",
        )
    states = log.states
    along = scenario.formation.offsets[:, 0]
    for i in range(states.shape[1]):
        # front robots wider, so a robot driving in another's track still shows as a coloured rim
        width = 2.8 if along[i] > along.mean() else 1.3
        ax.plot(states[:, i, 0], states[:, i, 1], color=robot_color(i), lw=width, label=f"robot {i}",
                gid=f"robot-{i}-path")
    outline = payload_outline(scenario.formation)
    for n, k in enumerate(snapshot_indices(log.t, snapshot_every_s)):
        xy = states[k][outline, :2]
        ax.add_patch(
            Polygon(
                xy, closed=True, facecolor="0.55", edgecolor="0.2", alpha=0.35, lw=0.8,
                label="formation snapshots" if n == 0 else None, gid=f"snapshot-{k}", zorder=3,
            )
        )
        draw_bodies(ax, states[k], body_radii_of(scenario, log), gid=f"bodies-{k}")
    touching = first_contact_index(scenario, log)
    if touching is not None:
        draw_bodies(ax, states[touching], body_radii_of(scenario, log), gid="first-contact", edge="red")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        ax.legend(loc="best", fontsize="small", framealpha=0.85)


def body_radii_of(scenario: Scenario, log: RunLog) -> np.ndarray:
    """Body radius of each robot (m): the log's, else the scenario's."""
    from formation_mpc.world.bodies import body_radii

    radii = getattr(log, "radii", None)
    if radii is not None:
        return np.asarray(radii, dtype=float)
    return body_radii(scenario.formation, scenario.settings.robot.radius_m)


def first_contact_index(scenario: Scenario, log: RunLog) -> int | None:
    """Index of the first recorded state in which two bodies overlap, or None."""
    from formation_mpc.sim.contacts import contact_summary

    return contact_summary(log.states, body_radii_of(scenario, log), log.t)["first_contact_step"]


def draw_bodies(ax: Axes, state: np.ndarray, radii: np.ndarray, gid: str, edge: str = "0.1") -> None:
    """Each robot's body as a disc to scale (radius in m) at ``state`` (n, 4), with a heading tick."""
    from matplotlib.patches import Circle

    for i in range(state.shape[0]):
        x, y, theta = state[i, :3]
        ax.add_patch(Circle((x, y), radii[i], facecolor=robot_color(i), edgecolor=edge, alpha=0.55,
                            lw=1.4 if edge != "0.1" else 0.5, zorder=4, gid=f"{gid}-robot-{i}"))
        ax.plot([x, x + radii[i] * np.cos(theta)], [y, y + radii[i] * np.sin(theta)], color="0.1", lw=0.6,
                zorder=5)


def draw_speeds(ax: Axes, scenario: Scenario, log: RunLog, legend: bool = True) -> None:
    """Speed of each robot (solid) against its reference speed (dashed), m/s over s."""
    n = log.states.shape[1]
    for i in range(n):
        ax.plot(log.t, log.states[:, i, 3], color=robot_color(i), lw=1.5, label=f"robot {i}",
                gid=f"robot-{i}-speed")
    for i in range(n):
        ax.plot(
            log.t[: log.steps], log.references[:, i, 3], color=robot_color(i), lw=1.0, ls="--", alpha=0.8,
            label="reference (dashed)" if i == 0 else None, gid=f"robot-{i}-reference-speed",
        )
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_ylim(bottom=min(0.0, float(np.min(log.states[:, :, 3])) - 0.1))
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        ax.legend(loc="best", fontsize="small", framealpha=0.85)


def draw_formation(
    ax: Axes, scenario: Scenario, log: RunLog, legend: bool = True, min_span_m: float = 0.1
) -> None:
    """Distance of each side pair over time against its nominal distance (m over s).

    The distance axis spans at least ``min_span_m`` either side of the
    nominal distances, so millimetre oscillations do not look like failures.
    """
    from formation_mpc.sim.metrics import pair_distances

    formation = scenario.formation
    pairs = formation.side_pairs
    dist = pair_distances(log.states[:, :, :2], pairs)
    styles = ("-", "-", "-", "-", "--", "--", ":", ":")
    for p, (i, j) in enumerate(pairs):
        ax.plot(
            log.t, dist[:, p], color=f"C{(p + 4) % 10}", lw=1.4, ls=styles[p % len(styles)],
            label=pair_label(i, j), gid=f"pair-{i}-{j}-distance",
        )
    targets = sorted({round(formation.nominal_distance(i, j), 9) for i, j in pairs})
    for n, d in enumerate(targets):
        ax.axhline(d, color="0.1", lw=1.0, ls="--", label=f"target {d:.2f} m" if n < 3 else None,
                   gid=f"target-{d:.3f}", zorder=1.5)
    radii = body_radii_of(scenario, log)
    touch = min(radii[i] + radii[j] for i, j in pairs) if pairs else 0.0
    if float(np.min(dist)) < touch + min_span_m:  # bodies came near touching: show where they do
        ax.axhline(touch, color="red", lw=1.0, ls=":", label=f"bodies touch {touch:.2f} m",
                   gid="contact-distance")
    low = min(min(targets) - min_span_m, float(np.min(dist)))
    high = max(max(targets) + min_span_m, float(np.max(dist)))
    pad = 0.04 * (high - low)
    ax.set_ylim(low - pad, high + pad)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pair distance (m)")
    ax.grid(True, lw=0.4, alpha=0.5)
    if legend:
        ax.legend(loc="best", fontsize="small", framealpha=0.85, ncol=2)


def _outcome_text(metrics: dict[str, Any] | None) -> str:
    if not metrics:
        return ""
    ttg = metrics.get("time_to_goal_s")
    reached = f"goal in {ttg:.2f} s" if ttg is not None else str(metrics.get("outcome", ""))
    return (
        f"{reached}; formation deviation mean {metrics['formation_deviation_mean_m']:.3f} m, "
        f"max {metrics['formation_deviation_max_m']:.3f} m"
    )


def run_figure(
    scenario: Scenario,
    log: RunLog,
    metrics: dict[str, Any] | None = None,
    snapshot_every_s: float = 2.0,
    width_in: float = 18.0,
    height_in: float = 5.2,
    dpi: float = 100.0,
) -> Figure:
    """The paper's three panels of one run side by side: tracking, speeds, formation.

    Parameters
    ----------
    scenario, log : Scenario, RunLog
        The run.
    metrics : dict, optional
        Its metrics, summarized in the title.
    snapshot_every_s : float
        Time between formation snapshots in the plan view (s).
    width_in, height_in, dpi : float
        Figure size (inches) and resolution (dots per inch); the defaults give
        1800 x 520 px.
    """
    fig = new_figure(width_in, height_in, dpi)
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.5, 1.0, 1.0]})
    draw_tracking(axes[0], scenario, log, snapshot_every_s)
    draw_speeds(axes[1], scenario, log)
    draw_formation(axes[2], scenario, log)
    axes[0].set_title("Trajectory tracking")
    axes[1].set_title("Speed profiles")
    axes[2].set_title("Formation maintenance")
    name = STRATEGY_TITLES.get(scenario.settings.strategy.name, scenario.settings.strategy.name)
    fig.suptitle(f"{name}, {scenario.name} path: {_outcome_text(metrics)}".rstrip(": "), fontsize="large")
    return fig


def grid_figure(
    runs: Sequence[tuple[Scenario, RunLog]],
    title: str | None = None,
    snapshot_every_s: float = 3.0,
    width_in: float = 16.0,
    row_height_in: float = 4.0,
    dpi: float = 100.0,
) -> Figure:
    """One strategy on several paths: a row per path, columns tracking, speed, formation.

    The layout of the paper's Figs. 2 and 3 (rows straight, turn, curved).

    Parameters
    ----------
    runs : sequence of (Scenario, RunLog)
        One run per row, top to bottom.
    title : str, optional
        Figure title.
    snapshot_every_s : float
        Time between formation snapshots in the plan views (s).
    width_in, row_height_in, dpi : float
        Figure width and height per row (inches) and resolution (dots per
        inch); the defaults give 1600 px wide, 400 px per row.
    """
    if not runs:
        raise InputError("grid figure: expected at least one run")
    fig = new_figure(width_in, row_height_in * len(runs), dpi)
    axes = np.atleast_2d(fig.subplots(len(runs), 3, gridspec_kw={"width_ratios": [1.4, 1.0, 1.0]}))
    letters = "abcdefghijklmnopqrstuvwxyz"
    for r, (scenario, log) in enumerate(runs):
        first = r == 0
        draw_tracking(axes[r, 0], scenario, log, snapshot_every_s, legend=first)
        draw_speeds(axes[r, 1], scenario, log, legend=first)
        draw_formation(axes[r, 2], scenario, log, legend=first)
        for c, what in enumerate(("trajectory tracking", "speed profiles", "formation maintenance")):
            n = 3 * r + c
            label = f"({letters[n % 26]}) {scenario.name}: {what}"
            axes[r, c].set_title(label, fontsize="medium", loc="left")
    if title:
        fig.suptitle(title, fontsize="x-large")
    return fig
