"""A run's full record as ``log.npz``: every logged array and the scenario's geometry.

``trajectory.csv`` holds what a spreadsheet needs; ``log.npz`` beside it holds
what re-plotting, viewing, animating and exporting need, so a saved run folder
can be turned into any of them without simulating again:

* ``log.<field>``: every field of :class:`~formation_mpc.sim.simulation.RunLog`
  (states, inputs, references, predictions, modes, blend, solve times, ...),
  scalars as 0-d arrays, ``None`` left out;
* ``scenario.*``: the path label, the centerline and every robot's track
  (samples, speed profile, centreline heading and curvature, speed cap), the
  formation's offsets, side pairs and body radii (if the formation file gives
  them), the start states, and the world (racks, arena) if the run had one.

Arrays are stored as float64 (or their own integer, boolean or string type),
so a reloaded run equals the simulated one bit for bit. The settings come from
the folder's ``config.toml`` and the leader graph is rebuilt from them.
"""

from __future__ import annotations

import dataclasses
import io
import typing
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from formation_mpc.errors import InputError

LOG_FILE = "log.npz"
FORMAT_VERSION = 1
_PATH_FIELDS = ("x", "y", "yaw", "curvature", "s")


def _put_path(out: dict[str, np.ndarray], prefix: str, path: Any) -> None:
    for name in _PATH_FIELDS:
        out[f"{prefix}.{name}"] = np.asarray(getattr(path, name), dtype=float)


def _get_path(data: Any, prefix: str) -> Any:
    from formation_mpc.world.path import Path

    return Path(**{name: np.asarray(data[f"{prefix}.{name}"], dtype=float) for name in _PATH_FIELDS})


def archive_arrays(scenario: Any, log: Any) -> dict[str, np.ndarray]:
    """The named arrays of ``log.npz`` for a run (see the module docstring)."""
    out: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION)}
    for f in dataclasses.fields(log):
        value = getattr(log, f.name)
        if value is None:
            continue
        if isinstance(value, np.ndarray) and value.dtype == object:
            value = value.astype(str)
        out[f"log.{f.name}"] = np.asarray(value)
    out["scenario.name"] = np.array(scenario.name)
    _put_path(out, "scenario.centerline", scenario.centerline)
    out["scenario.formation.offsets"] = np.asarray(scenario.formation.offsets, dtype=float)
    pairs = np.asarray(scenario.formation.side_pairs, dtype=np.int64)
    out["scenario.formation.side_pairs"] = pairs.reshape(-1, 2)
    out["scenario.formation.name"] = np.array(scenario.formation.name)
    if getattr(scenario.formation, "radii", None) is not None:
        out["scenario.formation.radii"] = np.asarray(scenario.formation.radii, dtype=float)
    world = getattr(scenario, "world", None)
    if world is not None:
        out["scenario.world.racks"] = np.asarray(world.racks, dtype=float).reshape(-1, 4)
        out["scenario.world.names"] = np.array(list(world.names), dtype=str)
        out["scenario.world.source"] = np.array(world.source)
        if world.arena is not None:
            out["scenario.world.arena"] = np.asarray(world.arena, dtype=float)
    out["scenario.initial_states"] = np.asarray(scenario.initial_states, dtype=float)
    out["scenario.robots"] = np.array(len(scenario.tracks))
    for i, track in enumerate(scenario.tracks):
        prefix = f"scenario.tracks.{i}"
        _put_path(out, f"{prefix}.path", track.path)
        for name in ("speed", "center_yaw", "center_curvature", "speed_cap"):
            out[f"{prefix}.{name}"] = np.asarray(getattr(track, name), dtype=float)
    return out


def archive_bytes(scenario: Any, log: Any) -> bytes:
    """``log.npz`` as bytes (compressed), ready for an atomic write."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **archive_arrays(scenario, log))
    return buffer.getvalue()


def _scalar(value: np.ndarray, hint: Any) -> Any:
    item = value.item()
    if hint is str or isinstance(item, str):
        return str(item)
    if isinstance(item, bool):
        return item
    if isinstance(item, int) and hint is not int and float in typing.get_args(hint):
        return float(item)
    return item


def log_from_arrays(data: Any) -> Any:
    """The :class:`RunLog` stored under ``log.*`` in ``data`` (a loaded ``log.npz``)."""
    from formation_mpc.sim.simulation import RunLog

    hints = typing.get_type_hints(RunLog)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(RunLog):
        key = f"log.{f.name}"
        if key not in data:
            no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
            if no_default and type(None) in typing.get_args(hints.get(f.name)):
                values[f.name] = None  # stored as absent
            continue
        value = np.asarray(data[key])
        if value.ndim == 0:
            values[f.name] = _scalar(value, hints.get(f.name))
        elif value.dtype.kind == "U":
            values[f.name] = value.astype(object)
        else:
            values[f.name] = value
    return RunLog(**values)


def scenario_from_arrays(data: Any, settings: Any) -> Any:
    """The :class:`Scenario` stored under ``scenario.*``, with ``settings`` and its leader graph."""
    from formation_mpc.world.formation import Formation
    from formation_mpc.world.scenarios import Scenario
    from formation_mpc.world.strategies import make_strategy
    from formation_mpc.world.track import RobotTrack

    radii = data.get("scenario.formation.radii")
    formation = Formation(
        offsets=np.asarray(data["scenario.formation.offsets"], dtype=float),
        side_pairs=tuple((int(i), int(j)) for i, j in np.asarray(data["scenario.formation.side_pairs"])),
        name=str(np.asarray(data["scenario.formation.name"]).item()),
        radii=None if radii is None else np.asarray(radii, dtype=float),
    )
    world = None
    if "scenario.world.racks" in data:
        from formation_mpc.world.obstacles import World

        arena = data.get("scenario.world.arena")
        world = World(
            racks=np.asarray(data["scenario.world.racks"], dtype=float),
            names=tuple(str(v) for v in np.asarray(data["scenario.world.names"])),
            arena=None if arena is None else np.asarray(arena, dtype=float),
            source=str(np.asarray(data["scenario.world.source"]).item()),
        )
    tracks = []
    for i in range(int(np.asarray(data["scenario.robots"]).item())):
        prefix = f"scenario.tracks.{i}"
        tracks.append(RobotTrack(
            path=_get_path(data, f"{prefix}.path"),
            **{name: np.asarray(data[f"{prefix}.{name}"], dtype=float)
               for name in ("speed", "center_yaw", "center_curvature", "speed_cap")},
        ))
    return Scenario(
        name=str(np.asarray(data["scenario.name"]).item()),
        settings=settings,
        centerline=_get_path(data, "scenario.centerline"),
        formation=formation,
        strategy=make_strategy(settings, formation),
        tracks=tuple(tracks),
        initial_states=np.asarray(data["scenario.initial_states"], dtype=float),
        world=world,
    )


def read_run_folder(run_dir: str | FilePath) -> tuple[Any, Any, dict[str, Any]]:
    """Read a saved run folder back: ``(scenario, log, metrics)``.

    Raises
    ------
    InputError
        When the folder, its ``metrics.json``, ``config.toml`` or ``log.npz``
        is missing or unreadable (the message names the file).
    """
    import json

    from formation_mpc.settings.schema import resolve_settings

    folder = FilePath(run_dir)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such run folder (expected the --out folder of a run)")
    for name in ("metrics.json", "config.toml", LOG_FILE):
        if not (folder / name).is_file():
            hint = " (saved before runs kept log.npz: run it again with --out)" if name == LOG_FILE else ""
            raise InputError(f"{folder / name}: missing; not a complete run folder{hint}")
    try:
        metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{folder / 'metrics.json'}: cannot read ({exc})") from None
    settings = resolve_settings(None, folder / "config.toml", None)
    try:
        with np.load(folder / LOG_FILE, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"{folder / LOG_FILE}: cannot read ({exc})") from None
    try:
        log = log_from_arrays(arrays)
        scenario = scenario_from_arrays(arrays, settings)
    except (KeyError, TypeError) as exc:
        raise InputError(f"{folder / LOG_FILE}: incomplete run record ({exc})") from None
    return scenario, log, metrics
