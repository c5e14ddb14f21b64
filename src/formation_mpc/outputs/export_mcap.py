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
* ``/paths`` (``foxglove.SceneUpdate``): one message at t = 0, the centerline
  and every robot's offset path.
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
_ENTITY_ARRAYS = ("arrows", "cubes", "spheres", "cylinders", "triangles", "texts", "models")
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": {"type": "object", "title": "duration",
                 "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0}}},
    "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _obj("foxglove.KeyValuePair",
                                                {"key": {"type": "string"}, "value": {"type": "string"}})},
    "lines": {"type": "array", "items": _LINE},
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


def _entity(entity_id: str, t_s: float, lines: list[dict], metadata: dict[str, str]) -> dict[str, Any]:
    return {
        "timestamp": stamp(t_s), "frame_id": FRAME_ID, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
        "lines": lines, **{name: [] for name in _ENTITY_ARRAYS},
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
    """
    require_mcap()
    from mcap.writer import Writer

    from formation_mpc import __version__
    from formation_mpc.outputs.io import planned
    from formation_mpc.outputs.plots import payload_outline
    from formation_mpc.sim.metrics import formation_deviation

    path = FilePath(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    n = log.states.shape[1]
    outline = payload_outline(scenario.formation)
    deviation = np.max(formation_deviation(log.states[:, :, :2], scenario.formation), axis=1)
    counts: dict[str, int] = {}
    try:
        with open(tmp, "wb") as stream:
            writer = Writer(stream)
            writer.start(profile="", library=f"formation-mpc {__version__}")
            schema_ids = {
                name: writer.register_schema(
                    name=name, encoding="jsonschema", data=json.dumps(schema).encode()
                )
                for name, schema in SCHEMAS.items()
            }
            channels: dict[str, int] = {}

            def channel(topic: str, schema: str) -> None:
                channels[topic] = writer.register_channel(
                    topic=topic, message_encoding="json", schema_id=schema_ids[schema]
                )
                counts[topic] = 0

            def send(topic: str, t_s: float, message: dict[str, Any]) -> None:
                ns = int(round(t_s * 1e9))
                writer.add_message(channels[topic], log_time=ns, publish_time=ns,
                                   data=json.dumps(message, separators=(",", ":")).encode(),
                                   sequence=counts[topic])
                counts[topic] += 1

            for i in range(n):
                channel(f"/robot_{i}/pose", "foxglove.PoseInFrame")
                channel(f"/robot_{i}/reference", "foxglove.PoseInFrame")
                channel(f"/robot_{i}/prediction", "foxglove.PosesInFrame")
                channel(f"/robot_{i}/state", "formation_mpc.RobotState")
            channel("/payload", "foxglove.SceneUpdate")
            channel("/paths", "foxglove.SceneUpdate")

            lines = [_line(scenario.centerline.points, False, (0.1, 0.1, 0.1, 1.0), 0.03)]
            for track in scenario.tracks:
                lines.append(_line(track.path.points, False, (0.3, 0.5, 0.9, 0.6), 0.015))
            send("/paths", 0.0, {"deletions": [], "entities": [
                _entity("paths", 0.0, lines, {"path": scenario.name})
            ]})
            has_plan = planned(log)
            for k in range(log.steps + 1):  # the final state too
                t = float(log.t[k])
                head = {"timestamp": stamp(t), "frame_id": FRAME_ID}
                final = k == log.steps
                for i in range(n):
                    x, y, theta, v = (float(c) for c in log.states[k, i])
                    send(f"/robot_{i}/pose", t, {**head, "pose": pose(x, y, theta)})
                    plan = not final and bool(has_plan[k, i])
                    ref = log.references[k, i] if plan else [None] * 4
                    if plan:
                        send(f"/robot_{i}/reference", t, {**head, "pose": pose(*ref[:3])})
                        send(f"/robot_{i}/prediction", t, {
                            **head, "poses": [pose(*p[:3]) for p in log.predictions[k, i]],
                        })
                    a, omega = (None, None) if final else (float(u) for u in log.inputs[k, i])
                    send(f"/robot_{i}/state", t, {
                        "t": t, "x": x, "y": y, "theta": theta, "v": v, "a": a, "omega": omega,
                        "ref_x": None if ref[0] is None else float(ref[0]),
                        "ref_y": None if ref[1] is None else float(ref[1]),
                        "ref_v": None if ref[3] is None else float(ref[3]),
                    })
                polygon = log.states[k, outline, :2]
                colour = deviation_rgba(deviation[k], deviation_scale_m)
                send("/payload", t, {"deletions": [], "entities": [_entity(
                    "payload", t, [_line(polygon, True, colour, 0.04)],
                    {"formation_deviation_m": f"{deviation[k]:.6f}"},
                )]})
            writer.finish()
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return counts
