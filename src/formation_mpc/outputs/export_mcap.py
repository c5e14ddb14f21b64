"""Export a run as an MCAP file that Foxglove-style viewers open.

Needs the ``mcap`` package (the ``mcap`` extra). Every message is JSON with
a JSON schema named like Foxglove's own (``foxglove.PoseInFrame``,
``foxglove.PosesInFrame``, ``foxglove.SceneUpdate``), so a viewer shows the
robots, plans and payload in its 3D panel without any plugin. Positions are
in m in the frame ``world`` (z = 0), headings become quaternions about z,
and log times are the simulated time in ns from 0.

Channels (``{i}`` is the robot index), one message per robot per control step
``k`` (the state at ``t[k]`` and the plan made from it, as in
``trajectory.csv``, the final state included) unless said otherwise; the
final state and the steps in which the team brakes after a break carry no
reference or prediction message (and ``null`` in the state's input and
reference fields where none applies):

* ``/robot_{i}/pose`` (``foxglove.PoseInFrame``): the robot's pose;
* ``/robot_{i}/reference`` (``foxglove.PoseInFrame``): the first reference
  state of its horizon;
* ``/robot_{i}/prediction`` (``foxglove.PosesInFrame``): its predicted horizon;
* ``/robot_{i}/state`` (``formation_mpc.RobotState``): ``t, x, y, theta, v, a,
  omega, ref_x, ref_y, ref_v`` for plot panels;
* ``/payload`` (``foxglove.SceneUpdate``): one message per step, the payload
  polygon through the robots, coloured by formation deviation;
* ``/paths`` (``foxglove.SceneUpdate``): one message at t = 0, the centerline,
  every robot's offset path and, for a run with a world, each rack and the
  arena walls (closed loops);
* ``/robots`` (``foxglove.SceneUpdate``): one message per step, each robot's
  footprint (a cylinder of its body radius, ``robot.radius_m`` unless the
  formation file gives radii, 0.1 m high) and its
  heading (a line from the centre, 1.6 radii long);
* ``/metrics`` (``formation_mpc.StepMetrics``): one message per step, numbers
  for plot panels: ``t`` (s), ``formation_deviation_max_m`` (largest side-pair
  deviation), ``clearance_m`` (smallest surface-to-surface distance of two
  footprints, negative on contact), ``min_pair_distance_m`` (centre to
  centre), ``tracking_error_m`` (formation centroid to centreline) and
  ``single_leader_weight`` (1 in single-leader mode, 0 in dual; the blend in a
  hybrid run).

The file's metadata records hold the run: ``config`` (every resolved setting
as ``section.field``, values JSON-encoded), ``metrics`` (the ``metrics.json``
mapping, values JSON-encoded, when given) and ``run`` (strategy, path, robot
count and the formation-mpc version).
"""

from __future__ import annotations

import json
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np

from formation_mpc.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from formation_mpc.sim.simulation import RunLog
    from formation_mpc.world.scenarios import Scenario

FRAME_ID = "world"
STEP_METRICS = (
    "t", "formation_deviation_max_m", "clearance_m", "min_pair_distance_m", "tracking_error_m",
    "single_leader_weight",
)
FOOTPRINT_HEIGHT_M = 0.1


def require_mcap() -> None:
    """Raise :class:`InputError` with the install hint when the ``mcap`` package is missing."""
    try:
        import mcap  # noqa: F401
    except ImportError:
        raise InputError('--export mcap needs the mcap extra: pip install "formation-mpc[mcap]"') from None


# -- JSON schemas (the subset of Foxglove's that we send) ----------------------------------------------

def _obj(title: str | None, props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, "required": required or list(props)}
    if title:
        out["title"] = title
    return out


_NUMBER = {"type": "number"}
_TIME = {
    "type": "object", "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0},
                   "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
}
_VECTOR3 = _obj("foxglove.Vector3", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER})
_POINT3 = _obj("foxglove.Point3", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER})
_QUATERNION = _obj("foxglove.Quaternion", {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER})
_POSE = _obj("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})
_COLOR = _obj("foxglove.Color", {"r": _NUMBER, "g": _NUMBER, "b": _NUMBER, "a": _NUMBER})
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType", "oneOf": [
        {"title": "LINE_STRIP", "const": 0},
        {"title": "LINE_LOOP", "const": 1},
        {"title": "LINE_LIST", "const": 2},
    ]},
    "pose": _POSE, "thickness": _NUMBER, "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _POINT3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
})
_CYLINDER = _obj("foxglove.CylinderPrimitive", {
    "pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUMBER, "top_scale": _NUMBER, "color": _COLOR,
})
_ENTITY_ARRAYS = ("arrows", "cubes", "spheres", "triangles", "texts", "models")
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": {"type": "object", "title": "duration",
                 "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0}}},
    "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _obj("foxglove.KeyValuePair",
                                                {"key": {"type": "string"}, "value": {"type": "string"}})},
    "lines": {"type": "array", "items": _LINE},
    "cylinders": {"type": "array", "items": _CYLINDER},
    **{name: {"type": "array"} for name in _ENTITY_ARRAYS},
})

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": _obj(
        "foxglove.PoseInFrame", {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}
    ),
    "foxglove.PosesInFrame": _obj(
        "foxglove.PosesInFrame",
        {"timestamp": _TIME, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": _POSE}},
    ),
    "foxglove.SceneUpdate": _obj(
        "foxglove.SceneUpdate",
        {"deletions": {"type": "array"}, "entities": {"type": "array", "items": _ENTITY}},
    ),
    "formation_mpc.RobotState": _obj(
        "formation_mpc.RobotState",
        {
            **{name: _NUMBER for name in ("t", "x", "y", "theta", "v")},
            # null at the final state (no input, no reference) and while the team brakes (no reference)
            **{name: {"type": ["number", "null"]} for name in ("a", "omega", "ref_x", "ref_y", "ref_v")},
        },
    ),
    "formation_mpc.StepMetrics": _obj(
        "formation_mpc.StepMetrics", {name: _NUMBER for name in STEP_METRICS},
    ),
}


# -- messages ------------------------------------------------------------------------------------------

def stamp(t_s: float) -> dict[str, int]:
    """Foxglove time ``{sec, nsec}`` of a time ``t_s`` >= 0 (s)."""
    ns = int(round(t_s * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def pose(x: float, y: float, theta: float) -> dict[str, Any]:
    """Foxglove pose of a planar pose: position (m) at z = 0, heading ``theta`` (rad) about z."""
    return {
        "position": {"x": float(x), "y": float(y), "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(0.5 * theta)), "w": float(np.cos(0.5 * theta))},
    }


def _line(points: np.ndarray, loop: bool, rgba: tuple[float, float, float, float], thickness: float) -> dict:
    return {
        "type": 1 if loop else 0,
        "pose": pose(0.0, 0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": False,
        "points": [{"x": float(p[0]), "y": float(p[1]), "z": 0.0} for p in points],
        "color": {"r": float(rgba[0]), "g": float(rgba[1]), "b": float(rgba[2]), "a": float(rgba[3])},
        "colors": [],
        "indices": [],
    }


def _entity(
    entity_id: str, t_s: float, lines: list[dict], metadata: dict[str, str],
    cylinders: list[dict] | None = None,
) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_s), "frame_id": FRAME_ID, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
        "lines": lines, "cylinders": cylinders or [], **{name: [] for name in _ENTITY_ARRAYS},
    }


def _world_lines(world: Any) -> list[dict]:
    """The world's racks and arena walls as closed line loops (grey, black)."""
    if world is None:
        return []
    boxes = [(box, (0.45, 0.45, 0.45, 1.0)) for box in world.racks]
    if world.arena is not None:
        boxes.append((world.arena, (0.05, 0.05, 0.05, 1.0)))
    out = []
    for (x0, y0, x1, y1), rgba in boxes:
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
        out.append(_line(corners, True, rgba, 0.03))
    return out


def _footprint(i: int, t_s: float, state: np.ndarray, radius_m: float) -> dict[str, Any]:
    """Robot ``i``'s scene entity: a disc footprint (cylinder) and a heading line."""
    x, y, theta = (float(c) for c in state[:3])
    reach = 1.6 * radius_m
    tip = np.array([[x, y], [x + reach * np.cos(theta), y + reach * np.sin(theta)]])
    r, g, b = ROBOT_RGB[i % len(ROBOT_RGB)]
    body = {
        "pose": pose(x, y, theta) | {"position": {"x": x, "y": y, "z": 0.5 * FOOTPRINT_HEIGHT_M}},
        "size": {"x": 2.0 * radius_m, "y": 2.0 * radius_m, "z": FOOTPRINT_HEIGHT_M},
        "bottom_scale": 1.0, "top_scale": 1.0, "color": {"r": r, "g": g, "b": b, "a": 0.9},
    }
    return _entity(f"robot_{i}", t_s, [_line(tip, False, (0.05, 0.05, 0.05, 1.0), 0.02)],
                   {"robot": str(i), "radius_m": f"{radius_m:g}"}, cylinders=[body])


# tab10, as in the figures and the HTML view
ROBOT_RGB = tuple(
    tuple(int(h[k:k + 2], 16) / 255.0 for k in (1, 3, 5))
    for h in ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
              "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
)


def run_metadata(scenario: Scenario, metrics: dict[str, Any] | None) -> dict[str, dict[str, str]]:
    """The file's metadata records: ``config``, ``metrics`` (if given) and ``run``; string values."""
    from formation_mpc import __version__
    from formation_mpc.outputs.io import _jsonable
    from formation_mpc.settings.schema import to_dict

    config = {
        f"{section}.{name}": json.dumps(value)
        for section, values in to_dict(scenario.settings).items() for name, value in values.items()
    }
    records = {"config": config}
    if metrics is not None:
        records["metrics"] = {k: json.dumps(v) for k, v in _jsonable(metrics).items()}
    records["run"] = {
        "strategy": scenario.settings.strategy.name, "path": scenario.name,
        "robots": str(scenario.formation.size), "formation_mpc_version": __version__,
    }
    return records


def step_metrics(scenario: Scenario, log: RunLog) -> dict[str, np.ndarray]:
    """Each field of ``/metrics`` at every recorded state (S + 1 values each)."""
    from itertools import combinations

    from formation_mpc.outputs.series import clearance, max_deviation, robot_radii
    from formation_mpc.sim.metrics import pair_distances, tracking_error

    positions = log.states[:, :, :2]
    n = positions.shape[1]
    pairs = tuple(combinations(range(n), 2))
    blend = np.zeros(log.states.shape[0])
    if log.blend is not None and len(log.blend):
        blend[: len(log.blend)] = log.blend
        blend[len(log.blend):] = log.blend[-1]
    return {
        "t": np.asarray(log.t, dtype=float),
        "formation_deviation_max_m": max_deviation(log.states, scenario.formation),
        "clearance_m": clearance(log.states, robot_radii(scenario)),
        "min_pair_distance_m": np.min(pair_distances(positions, pairs), axis=1),
        "tracking_error_m": tracking_error(positions, scenario.centerline),
        "single_leader_weight": blend,
    }


def deviation_rgba(deviation_m: float, scale_m: float) -> tuple[float, float, float, float]:
    """Green at 0 m, through yellow, to red at ``scale_m`` (m) and beyond; alpha 0.9."""
    f = float(np.clip(deviation_m / scale_m, 0.0, 1.0))
    return (min(1.0, 2.0 * f), min(1.0, 2.0 * (1.0 - f)), 0.1, 0.9)


def write_mcap(
    scenario: Scenario,
    log: RunLog,
    path: str | FilePath,
    deviation_scale_m: float = 0.25,
    metrics: dict[str, Any] | None = None,
) -> dict[str, int]:
    """Write a run as MCAP (see the module docstring for channels); returns messages per topic.

    Parameters
    ----------
    scenario, log : Scenario, RunLog
        The run.
    path : str or Path
        Output file; written to a temporary name and renamed when complete.
    deviation_scale_m : float
        Formation deviation (m) drawn fully red on the payload polygon.
    metrics : dict, optional
        The run's ``metrics.json`` mapping, stored as the ``metrics`` metadata record.
    """
    require_mcap()
    from mcap.writer import Writer

    from formation_mpc import __version__

    path = FilePath(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library=f"formation-mpc {__version__}")
            topics = _Topics(writer, log.states.shape[1])
            for name, record in run_metadata(scenario, metrics).items():
                writer.add_metadata(name=name, data=record)
            _send_paths(topics, scenario)
            _send_steps(topics, scenario, log, deviation_scale_m)
            writer.finish()
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return topics.counts


class _Topics:
    """The file's channels, registered in the order of the module docstring, and the messages sent on each.

    Parameters
    ----------
    writer : mcap.writer.Writer
        A started writer.
    robots : int
        Team size: four channels per robot.
    """

    def __init__(self, writer: Any, robots: int) -> None:
        self.writer = writer
        self.schema_ids = {
            name: writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            for name, schema in SCHEMAS.items()
        }
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        for i in range(robots):
            self._channel(f"/robot_{i}/pose", "foxglove.PoseInFrame")
            self._channel(f"/robot_{i}/reference", "foxglove.PoseInFrame")
            self._channel(f"/robot_{i}/prediction", "foxglove.PosesInFrame")
            self._channel(f"/robot_{i}/state", "formation_mpc.RobotState")
        self._channel("/payload", "foxglove.SceneUpdate")
        self._channel("/paths", "foxglove.SceneUpdate")
        self._channel("/robots", "foxglove.SceneUpdate")
        self._channel("/metrics", "formation_mpc.StepMetrics")

    def _channel(self, topic: str, schema: str) -> None:
        self.channels[topic] = self.writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self.schema_ids[schema]
        )
        self.counts[topic] = 0

    def send(self, topic: str, t_s: float, message: dict[str, Any]) -> None:
        """``message`` as compact JSON on ``topic``, logged and published at ``t_s`` (s)."""
        ns = int(round(t_s * 1e9))
        self.writer.add_message(self.channels[topic], log_time=ns, publish_time=ns,
                                data=json.dumps(message, separators=(",", ":")).encode(),
                                sequence=self.counts[topic])
        self.counts[topic] += 1


def _send_paths(topics: _Topics, scenario: Scenario) -> None:
    """``/paths`` once, at 0 s: the centerline, each robot's offset path and the world's racks and arena."""
    lines = [_line(scenario.centerline.points, False, (0.1, 0.1, 0.1, 1.0), 0.03)]
    for track in scenario.tracks:
        lines.append(_line(track.path.points, False, (0.3, 0.5, 0.9, 0.6), 0.015))
    lines += _world_lines(getattr(scenario, "world", None))
    topics.send("/paths", 0.0, {"deletions": [], "entities": [
        _entity("paths", 0.0, lines, {"path": scenario.name})
    ]})


def _send_steps(topics: _Topics, scenario: Scenario, log: RunLog, deviation_scale_m: float) -> None:
    """At every recorded state, the final one too: each robot's messages, then payload, bodies, metrics."""
    from formation_mpc.outputs.io import planned
    from formation_mpc.outputs.plots import payload_outline
    from formation_mpc.outputs.series import robot_radii
    from formation_mpc.sim.metrics import formation_deviation

    n = log.states.shape[1]
    outline = payload_outline(scenario.formation)
    deviation = np.max(formation_deviation(log.states[:, :, :2], scenario.formation), axis=1)
    per_step = step_metrics(scenario, log)
    radii = robot_radii(scenario)
    has_plan = planned(log)
    for k in range(log.steps + 1):
        t = float(log.t[k])
        for i in range(n):
            _send_robot(topics, log, k, i, k < log.steps and bool(has_plan[k, i]))
        polygon = log.states[k, outline, :2]
        colour = deviation_rgba(deviation[k], deviation_scale_m)
        topics.send("/payload", t, {"deletions": [], "entities": [_entity(
            "payload", t, [_line(polygon, True, colour, 0.04)],
            {"formation_deviation_m": f"{deviation[k]:.6f}"},
        )]})
        topics.send("/robots", t, {"deletions": [], "entities": [
            _footprint(i, t, log.states[k, i], float(radii[i])) for i in range(n)
        ]})
        topics.send("/metrics", t, {name: float(v[k]) for name, v in per_step.items()})


def _send_robot(topics: _Topics, log: RunLog, k: int, i: int, plan: bool) -> None:
    """Robot ``i`` at recorded state ``k``: pose and state, and where it planned, reference and prediction."""
    t = float(log.t[k])
    head = {"timestamp": stamp(t), "frame_id": FRAME_ID}
    x, y, theta, v = (float(c) for c in log.states[k, i])
    topics.send(f"/robot_{i}/pose", t, {**head, "pose": pose(x, y, theta)})
    ref = log.references[k, i] if plan else [None] * 4
    if plan:
        topics.send(f"/robot_{i}/reference", t, {**head, "pose": pose(*ref[:3])})
        topics.send(f"/robot_{i}/prediction", t, {
            **head, "poses": [pose(*p[:3]) for p in log.predictions[k, i]],
        })
    a, omega = (None, None) if k == log.steps else (float(u) for u in log.inputs[k, i])
    topics.send(f"/robot_{i}/state", t, {
        "t": t, "x": x, "y": y, "theta": theta, "v": v, "a": a, "omega": omega,
        "ref_x": None if ref[0] is None else float(ref[0]),
        "ref_y": None if ref[1] is None else float(ref[1]),
        "ref_v": None if ref[3] is None else float(ref[3]),
    })
