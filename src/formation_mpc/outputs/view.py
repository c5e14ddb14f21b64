"""An interactive view of a run: one self-contained HTML file (Plotly), works offline.

The page has the scene on the left and three time series on the right:

* scene: the centreline and each robot's reference path, the world's racks
  and arena walls (a run with ``--world``); each robot as its
  disc footprint (radius ``robot.radius_m``, or the formation file's radii) with a heading line, its
  predicted horizon (dots) and its current reference (cross); the payload as
  the polygon through the robots, shaded from green (no deviation) to red
  (``deviation_scale_m`` or more); the leader graph in force as arrows from
  each follower to the robot it follows (a hybrid run switches between the
  single- and dual-leader graphs; the title names the mode and blend);
* time series, linked on one time axis: side-pair distances, speeds, and
  the clearance (smallest surface-to-surface distance between two
  footprints; below 0 m is a contact), each with a cursor at the current time.

Play, pause and a time slider drive it; clicking a time series jumps there.
The scene follows the team (a window 4 m wide around its centroid) or shows
the whole path (the buttons above it); the mouse wheel zooms.
Play, Pause and the jump are wired by the page's script (:func:`view_html`);
the slider is plain Plotly.
The plotly.js script is embedded in the file (about 5 MB), so the page needs
no network and no server. Needs the ``plotly`` package (a dependency).
"""

from __future__ import annotations

import json
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.outputs.series import clearance, leader_edges, max_deviation, robot_radii

DIV_ID = "formation-view"
ROBOT_COLORS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)
DISC_POINTS = 32
FOLLOW_HALF_WIDTH_M = 2.0


def require_plotly() -> None:
    """Raise :class:`InputError` with the install hint when plotly is missing."""
    try:
        import plotly  # noqa: F401
    except ImportError:
        raise InputError("view: needs plotly: pip install plotly") from None


def robot_color(i: int) -> str:
    """Colour of robot ``i`` (matplotlib's tab10, as in the figures)."""
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


def _r(values: Any) -> list:
    """Rounded plain list (0.1 mm), ``None`` for non-finite values (a gap in a line)."""
    arr = np.round(np.asarray(values, dtype=float), 4)
    return [float(v) if np.isfinite(v) else None for v in arr.ravel()]


def deviation_color(deviation_m: float, scale_m: float) -> str:
    """Payload fill: green at 0 m, through yellow, to red at ``scale_m`` and beyond (alpha 0.35)."""
    f = float(np.clip(deviation_m / scale_m, 0.0, 1.0))
    red, green = min(1.0, 2.0 * f), min(1.0, 2.0 * (1.0 - f))
    return f"rgba({int(255 * red)},{int(200 * green)},40,0.35)"


def frame_indices(n_states: int, max_frames: int) -> np.ndarray:
    """Every state, or an even stride over them with the last one kept, at most ``max_frames``."""
    if max_frames < 2:
        raise InputError(f"view: max_frames: expected at least 2, got {max_frames}")
    stride = max(1, int(np.ceil((n_states - 1) / (max_frames - 1))))
    idx = np.arange(0, n_states, stride)
    return idx if idx[-1] == n_states - 1 else np.append(idx, n_states - 1)


def follow_ranges(state: np.ndarray, half_width_m: float) -> dict[str, list[float]]:
    """Scene axis ranges centred on the team's centroid: ``half_width_m`` each side in x, 0.6 of it in y."""
    cx, cy = (float(v) for v in np.mean(state[:, :2], axis=0))
    hx, hy = half_width_m, 0.6 * half_width_m
    return {"xaxis.range": [round(cx - hx, 4), round(cx + hx, 4)],
            "yaxis.range": [round(cy - hy, 4), round(cy + hy, 4)]}


class _Scene:
    """The traces of the view, static and per frame, for one run."""

    def __init__(self, scenario: Any, log: Any, deviation_scale_m: float) -> None:
        self.scenario, self.log = scenario, log
        self.n = log.states.shape[1]
        self.radii = robot_radii(scenario)
        self.scale = deviation_scale_m
        self.deviation = max_deviation(log.states, scenario.formation)
        self.clearance = clearance(log.states, self.radii)
        from formation_mpc.outputs.io import planned

        self.planned = planned(log)
        from formation_mpc.outputs.plots import payload_outline

        self.outline = payload_outline(scenario.formation)
        self.edges = {m: leader_edges(scenario, m) for m in ("single", "dual", None)}
        circle = np.linspace(0.0, 2.0 * np.pi, DISC_POINTS + 1)
        self.circle = np.column_stack([np.cos(circle), np.sin(circle)])  # unit circle

    # -- per step -------------------------------------------------------------------------------------

    def mode(self, k: int) -> str | None:
        modes = self.log.modes
        if modes is None or len(modes) == 0:
            return None
        return str(modes[min(k, len(modes) - 1)])

    def dynamic(self, k: int, cursors: list[tuple[float, float]]) -> list[dict[str, Any]]:
        """The moving traces at state ``k``: payload, leader graph, robots, cursors."""
        log = self.log
        state = log.states[k]
        t = float(log.t[k])
        poly = state[np.append(self.outline, self.outline[0]), :2]
        traces: list[dict[str, Any]] = [{
            "x": _r(poly[:, 0]), "y": _r(poly[:, 1]),
            "fillcolor": deviation_color(self.deviation[k], self.scale),
        }]
        ex, ey = [], []
        for follower, leader in self.edges[self.mode(k) if self._hybrid else None]:
            a, b = state[follower, :2], state[leader, :2]
            tip = a + 0.8 * (b - a)
            ex += [a[0], tip[0], None]
            ey += [a[1], tip[1], None]
        traces.append({"x": [None if v is None else round(float(v), 4) for v in ex],
                       "y": [None if v is None else round(float(v), 4) for v in ey]})
        for i in range(self.n):
            has_plan = k < log.steps and bool(self.planned[k, i])
            x, y, theta = state[i, :3]
            disc = self.radii[i] * self.circle + (x, y)
            reach = 1.6 * self.radii[i]
            traces.append({"x": _r(disc[:, 0]), "y": _r(disc[:, 1])})
            traces.append({"x": _r([x, x + reach * np.cos(theta)]), "y": _r([y, y + reach * np.sin(theta)])})
            pred = log.predictions[k, i] if has_plan else np.zeros((0, 4))
            traces.append({"x": _r(pred[:, 0]), "y": _r(pred[:, 1])})
            ref = log.references[k, i] if has_plan else np.full(4, np.nan)
            traces.append({"x": _r([ref[0]]), "y": _r([ref[1]])})
        for lo, hi in cursors:
            traces.append({"x": [round(t, 4), round(t, 4)], "y": [lo, hi]})
        return traces

    @property
    def _hybrid(self) -> bool:
        return self.scenario.settings.strategy.name == "hybrid"

    def title(self, k: int) -> str:
        """The clock line: time, leader graph in force, deviation and clearance."""
        t = float(self.log.t[k])
        mode = self.mode(k)
        if self._hybrid and mode is not None and self.log.blend is not None:
            blend = float(self.log.blend[min(k, len(self.log.blend) - 1)])
            graph = f"hybrid, mode {mode} (single-leader weight {blend:.2f})"
        else:
            graph = f"{self.scenario.settings.strategy.name}-leader graph"
        return (
            f"t = {t:.2f} s | {graph} | payload deviation {1000 * self.deviation[k]:.1f} mm | "
            f"clearance {self.clearance[k]:.3f} m"
        )


def _box_outline(box: np.ndarray) -> tuple[list, list]:
    x0, y0, x1, y1 = (float(v) for v in box)
    return [x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0]


def _world_traces(world: Any) -> list[dict[str, Any]]:
    """The world's racks (filled grey, one trace) and arena walls (outline), if the run had a world."""
    if world is None:
        return []
    traces = []
    if len(world.racks):
        xs, ys = [], []
        for box in world.racks:
            bx, by = _box_outline(box)
            xs += [*bx, None]
            ys += [*by, None]
        traces.append({
            "type": "scatter", "mode": "lines", "x": xs, "y": ys, "fill": "toself", "name": "racks",
            "fillcolor": "rgba(120,120,120,0.45)", "line": {"color": "#555", "width": 1},
            "xaxis": "x", "yaxis": "y", "hoverinfo": "skip",
        })
    if world.arena is not None:
        ax, ay = _box_outline(world.arena)
        traces.append({
            "type": "scatter", "mode": "lines", "x": ax, "y": ay, "name": "arena walls",
            "line": {"color": "#222", "width": 2}, "xaxis": "x", "yaxis": "y", "hoverinfo": "skip",
        })
    return traces


def _static_traces(sc: _Scene) -> tuple[list[dict[str, Any]], list[tuple[float, float]]]:
    """Traces that never move (paths, whole time series) and the y range of each series panel."""
    scenario, log = sc.scenario, sc.log
    centre = scenario.centerline
    traces: list[dict[str, Any]] = [{
        "type": "scatter", "mode": "lines", "x": _r(centre.x), "y": _r(centre.y), "name": "centreline",
        "line": {"color": "#444", "dash": "dash", "width": 1}, "xaxis": "x", "yaxis": "y",
        "hoverinfo": "skip",
    }]
    traces += _world_traces(getattr(scenario, "world", None))
    for i, track in enumerate(scenario.tracks):
        traces.append({
            "type": "scatter", "mode": "lines", "x": _r(track.path.x), "y": _r(track.path.y),
            "name": f"robot {i} reference path", "legendgroup": f"robot{i}", "showlegend": False,
            "line": {"color": robot_color(i), "width": 1}, "opacity": 0.35, "xaxis": "x", "yaxis": "y",
            "hoverinfo": "skip",
        })
    t = _r(log.t)
    positions = log.states[:, :, :2]
    ranges = []
    # pair distances
    from formation_mpc.sim.metrics import pair_distances

    pairs = scenario.formation.side_pairs
    dist = pair_distances(positions, pairs)
    for p, (i, j) in enumerate(pairs):
        traces.append({
            "type": "scatter", "mode": "lines", "x": t, "y": _r(dist[:, p]), "name": f"robots {i}-{j}",
            "legendgroup": "pairs", "line": {"width": 1.2}, "xaxis": "x2", "yaxis": "y2",
        })
    ranges.append((float(np.min(dist)), float(np.max(dist))))
    speeds = log.states[:, :, 3]
    for i in range(sc.n):
        traces.append({
            "type": "scatter", "mode": "lines", "x": t, "y": _r(speeds[:, i]), "name": f"robot {i} speed",
            "legendgroup": f"robot{i}", "showlegend": False, "line": {"color": robot_color(i), "width": 1.2},
            "xaxis": "x3", "yaxis": "y3",
        })
    ranges.append((float(min(0.0, np.min(speeds))), float(np.max(speeds))))
    finite = np.where(np.isfinite(sc.clearance), sc.clearance, np.nan)
    traces.append({
        "type": "scatter", "mode": "lines", "x": t, "y": _r(finite), "name": "clearance",
        "line": {"color": "#333", "width": 1.2}, "xaxis": "x4", "yaxis": "y4", "showlegend": False,
    })
    traces.append({
        "type": "scatter", "mode": "lines", "x": [t[0], t[-1]], "y": [0.0, 0.0], "name": "contact",
        "line": {"color": "#d62728", "dash": "dot", "width": 1}, "xaxis": "x4", "yaxis": "y4",
        "showlegend": False, "hoverinfo": "skip",
    })
    low = float(np.nanmin(finite)) if np.any(np.isfinite(finite)) else 0.0
    high = float(np.nanmax(finite)) if np.any(np.isfinite(finite)) else 1.0
    ranges.append((min(0.0, low), high))
    return traces, [(round(lo - 0.05 * (hi - lo + 1e-9), 4), round(hi + 0.05 * (hi - lo + 1e-9), 4))
                    for lo, hi in ranges]


def _dynamic_styles(sc: _Scene) -> list[dict[str, Any]]:
    """Style of each moving trace (same order as :meth:`_Scene.dynamic`)."""
    styles: list[dict[str, Any]] = [
        {"mode": "lines", "fill": "toself", "name": "payload (shaded by deviation)",
         "line": {"color": "rgba(60,60,60,0.8)", "width": 1.5}, "hoverinfo": "skip"},
        {"mode": "lines+markers", "name": "leader graph (follower to leader)",
         "line": {"color": "#4b0082", "width": 2, "dash": "dot"},
         "marker": {"symbol": "arrow", "angleref": "previous", "size": 11, "color": "#4b0082"},
         "hoverinfo": "skip"},
    ]
    for i in range(sc.n):
        color = robot_color(i)
        group = {"legendgroup": f"robot{i}"}
        styles += [
            {"mode": "lines", "fill": "toself", "fillcolor": color, "line": {"color": "#222", "width": 1},
             "name": f"robot {i}", "meta": "robot", **group},
            {"mode": "lines", "line": {"color": "#111", "width": 2}, "name": f"robot {i} heading",
             "showlegend": False, "hoverinfo": "skip", **group},
            {"mode": "lines+markers", "line": {"color": color, "width": 1}, "name": f"robot {i} prediction",
             "marker": {"size": 4, "color": "#111"}, "showlegend": False, **group},
            {"mode": "markers",
             "marker": {"symbol": "x-thin", "size": 10, "line": {"width": 2, "color": color}},
             "name": f"robot {i} reference", "showlegend": False, **group},
        ]
    for axis in (2, 3, 4):
        styles.append({"mode": "lines", "line": {"color": "#000", "width": 1.5}, "name": "now",
                       "showlegend": False, "hoverinfo": "skip", "xaxis": f"x{axis}", "yaxis": f"y{axis}"})
    for s in styles[: len(styles) - 3]:
        s.setdefault("xaxis", "x")
        s.setdefault("yaxis", "y")
    return [{"type": "scatter", **s} for s in styles]


def _layout(sc: _Scene, ranges: list[tuple[float, float]], frames: np.ndarray) -> dict[str, Any]:
    log, scenario = sc.log, sc.scenario
    dt = float(scenario.settings.mpc.dt)
    stride = int(frames[1] - frames[0]) if frames.size > 1 else 1
    frame_ms = max(20, int(round(1000 * stride * dt)))
    pts = np.concatenate([scenario.centerline.points, log.states[:, :, :2].reshape(-1, 2)])
    lo, hi = pts.min(axis=0) - 0.6, pts.max(axis=0) + 0.6
    whole = {"xaxis.range": [float(lo[0]), float(hi[0])], "yaxis.range": [float(lo[1]), float(hi[1])]}
    follow = follow_ranges(log.states[int(frames[0])], FOLLOW_HALF_WIDTH_M)
    series_x = [float(log.t[0]), float(log.t[-1])]
    panel = {"domain": [0.62, 1.0], "range": series_x, "matches": "x4"}
    steps = [{
        "method": "animate", "label": f"{float(log.t[k]):.2f}",
        "args": [[str(int(k))], {"mode": "immediate", "frame": {"duration": 0, "redraw": False},
                                 "transition": {"duration": 0}}],
    } for k in frames]
    name = scenario.settings.strategy.name
    radii = ", ".join(f"{r:g}" for r in np.unique(sc.radii))
    return {
        "title": {"text": sc.title(int(frames[0])), "x": 0.01, "font": {"size": 14}},
        "height": 760, "margin": {"l": 60, "r": 20, "t": 80, "b": 150},
        "hovermode": "closest", "plot_bgcolor": "#fafafa",
        "legend": {"orientation": "h", "y": -0.2, "yanchor": "top", "x": 0.0, "font": {"size": 10}},
        "xaxis": {"domain": [0.0, 0.56], "range": follow["xaxis.range"], "title": {"text": "x (m)"}},
        "yaxis": {"domain": [0.0, 1.0], "range": follow["yaxis.range"], "scaleanchor": "x",
                  "scaleratio": 1, "title": {"text": "y (m)"}},
        "xaxis2": {**panel, "anchor": "y2", "showticklabels": False},
        "yaxis2": {"domain": [0.70, 1.0], "range": list(ranges[0]), "title": {"text": "pair distance (m)"},
                   "anchor": "x2"},
        "xaxis3": {**panel, "anchor": "y3", "showticklabels": False},
        "yaxis3": {"domain": [0.36, 0.66], "range": list(ranges[1]), "title": {"text": "speed (m/s)"},
                   "anchor": "x3"},
        "xaxis4": {"domain": [0.62, 1.0], "range": series_x, "anchor": "y4", "title": {"text": "t (s)"}},
        "yaxis4": {"domain": [0.02, 0.32], "range": list(ranges[2]), "title": {"text": "clearance (m)"},
                   "anchor": "x4"},
        "annotations": [{
            "text": f"{name} strategy, {scenario.name} path, {sc.n} robots, footprint radius {radii} m",
            "xref": "paper", "yref": "paper", "x": 0.0, "y": 1.06, "showarrow": False, "xanchor": "left",
            "font": {"size": 11, "color": "#555"},
        }],
        "updatemenus": [{
            "type": "buttons", "direction": "left", "x": 0.0, "y": -0.02, "xanchor": "left", "yanchor": "top",
            "pad": {"t": 40, "r": 10}, "showactive": False,
            "buttons": [
                {"label": "Play", "method": "skip",
                 "args": [None, {"frame": {"duration": frame_ms, "redraw": False}, "fromcurrent": True,
                                 "transition": {"duration": 0}, "mode": "immediate"}]},
                {"label": "Pause", "method": "skip",
                 "args": [[None], {"frame": {"duration": 0, "redraw": False}, "mode": "immediate",
                                   "transition": {"duration": 0}}]},
            ],
        }, {
            "type": "buttons", "direction": "left", "x": 0.56, "y": 1.0,
            "xanchor": "right", "yanchor": "bottom",
            "pad": {"b": 4}, "showactive": True, "active": 0, "font": {"size": 11},
            "buttons": [
                {"label": "Follow the team", "name": "follow", "method": "skip", "args": [follow]},
                {"label": "Whole path", "name": "whole", "method": "skip", "args": [whole]},
            ],
        }],
        "sliders": [{
            "active": 0, "x": 0.1, "len": 0.9, "y": -0.02, "yanchor": "top", "pad": {"t": 30},
            "currentvalue": {"prefix": "t = ", "suffix": " s", "visible": True, "font": {"color": "#111"}},
            "font": {"color": "rgba(0,0,0,0)"},  # one label per frame would overlap: the value shows above
            "transition": {"duration": 0}, "steps": steps,
        }],
    }


_PAGE_SCRIPT = """
var gd = document.getElementById('{plot_id}');
var info = FRAME_INFO_JSON, follow = true, shown = FIRST_FRAME;
// recentre only when the team has moved a quarter of the window from its centre: a relayout
// per frame would slow playback to a crawl
function centreOn(name, always) {
  var c = info[name] && info[name].centre;
  if (!c) { return; }
  var L = gd._fullLayout, x = L.xaxis.range, y = L.yaxis.range;
  var far = Math.abs((x[0] + x[1]) - (c[0][0] + c[0][1])) > 0.25 * (c[0][1] - c[0][0])
         || Math.abs((y[0] + y[1]) - (c[1][0] + c[1][1])) > 0.25 * (c[1][1] - c[1][0]);
  if (always || far) {
    Plotly.relayout(gd, {'xaxis.range': c[0], 'yaxis.range': c[1]}).catch(function () {});
  }
}
// Play and Pause run here: an animation that Pause interrupts rejects its promise, which
// plotly's own button handler would leave unhandled (a page error); these handle it.
function animate(args) { Plotly.animate(gd, args[0], args[1]).catch(function () {}); }
gd.on('plotly_buttonclicked', function (event) {
  var button = event.button;
  if (!button || !button.args) { return; }
  if (button.name === 'follow') { follow = true; centreOn(shown, true); }
  else if (button.name === 'whole') {
    follow = false;
    Plotly.relayout(gd, button.args[0]).catch(function () {});
  }
  else { animate(button.args); }
});
gd.on('plotly_animatingframe', function (event) {
  var frame = info[event.name];
  if (frame === undefined) { return; }
  shown = event.name;
  gd.layout.title.text = frame.title;
  var node = gd.querySelector('.gtitle');
  if (node) { node.textContent = frame.title; }
  if (follow) { centreOn(event.name, false); }
});
gd.on('plotly_click', function (event) {
  var point = event.points && event.points[0];
  if (!point || point.xaxis._id === 'x') { return; }
  var steps = gd.layout.sliders[0].steps, best = 0, gap = Infinity;
  for (var s = 0; s < steps.length; s++) {
    var d = Math.abs(parseFloat(steps[s].label) - point.x);
    if (d < gap) { gap = d; best = s; }
  }
  animate(steps[best].args);
});
"""


def view_figure(
    scenario: Any, log: Any, max_frames: int = 600, deviation_scale_m: float = 0.25
) -> dict[str, Any]:
    """The view as a Plotly figure mapping (``data``, ``layout``, ``frames``).

    Parameters
    ----------
    scenario, log : Scenario, RunLog
        The run.
    max_frames : int
        Most animation frames; a longer run is shown every few steps (the last
        state always included).
    deviation_scale_m : float
        Formation deviation (m) at which the payload is shaded fully red.
    """
    if not deviation_scale_m > 0:
        raise InputError(
            f"view: deviation_scale_m: expected a positive distance (m), got {deviation_scale_m}"
        )
    sc = _Scene(scenario, log, deviation_scale_m)
    static, ranges = _static_traces(sc)
    frames_at = frame_indices(log.states.shape[0], max_frames)
    styles = _dynamic_styles(sc)
    first = sc.dynamic(int(frames_at[0]), ranges)
    data = static + [{**style, **moving} for style, moving in zip(styles, first, strict=True)]
    moving_ids = list(range(len(static), len(data)))
    frames = [{
        "name": str(int(k)), "traces": moving_ids, "data": sc.dynamic(int(k), ranges),
        "layout": {"title": {"text": sc.title(int(k))}, "meta": {"follow": list(
            follow_ranges(log.states[int(k)], FOLLOW_HALF_WIDTH_M).values()
        )}},
    } for k in frames_at]
    return {"data": data, "layout": _layout(sc, ranges, frames_at), "frames": frames}


def view_html(scenario: Any, log: Any, **options: Any) -> str:
    """The view as one self-contained HTML page (plotly.js embedded); see :func:`view_figure`."""
    require_plotly()
    import plotly.io as pio

    figure = view_figure(scenario, log, **options)
    info = json.dumps({
        f["name"]: {"title": f["layout"]["title"]["text"], "centre": f["layout"]["meta"]["follow"]}
        for f in figure["frames"]
    }).replace("</", "<\\/")  # never close the script element early
    first = json.dumps(figure["frames"][0]["name"])
    title = f"formation-mpc: {scenario.settings.strategy.name} on {scenario.name}"
    html = pio.to_html(
        figure, include_plotlyjs=True, full_html=True, auto_play=False, validate=False, div_id=DIV_ID,
        post_script=_PAGE_SCRIPT.replace("FRAME_INFO_JSON", info).replace("FIRST_FRAME", first),
        config={"displaylogo": False, "responsive": True, "scrollZoom": True},
        default_width="100%", default_height="760px",
    )
    return html.replace("<head>", f"<head><meta charset=\"utf-8\"><title>{_escape(title)}</title>", 1)


def _escape(text: str) -> str:
    return json.dumps(text)[1:-1].replace("<", "&lt;").replace(">", "&gt;")


def write_view(scenario: Any, log: Any, path: str | FilePath, **options: Any) -> FilePath:
    """Write :func:`view_html` to ``path`` (through a temporary file and a rename)."""
    from formation_mpc.outputs.io import write_atomic

    path = FilePath(path)
    write_atomic(path, view_html(scenario, log, **options))
    return path
