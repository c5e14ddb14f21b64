"""Scenarios: built-in warehouse paths, waypoint CSV files, and the scenario built from them."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path as FilePath

from dataclasses import dataclass

import numpy as np

from formation_mpc.config import Settings
from formation_mpc.errors import InputError
from formation_mpc.formation import Formation, make_formation, path_to_global
from formation_mpc.path import Path, spline_path
from formation_mpc.reference import RobotTrack
from formation_mpc.speed import speed_profile, stop_cap
from formation_mpc.strategies import LeaderGraph, make_strategy

BUILTIN_WAYPOINTS: dict[str, list[tuple[float, float]]] = {
    # the authors' waypoints (m)
    "straight": [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0), (20.0, 0.0)],
    "turn": [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0), (15.0, 2.0), (15.0, 5.0)],
    "curved": [(0.0, 0.0), (5.0, 2.0), (10.0, 0.0), (15.0, 2.0), (20.0, 0.0)],
}
PAPER_PATHS = ("straight", "turn", "curved")


def path_names() -> tuple[str, ...]:
    """Names of the built-in paths."""
    return tuple(BUILTIN_WAYPOINTS)


def builtin_waypoints(name: str) -> np.ndarray:
    """Waypoints (n, 2) of a built-in path (m)."""
    if name not in BUILTIN_WAYPOINTS:
        raise InputError(
            f"path: unknown built-in path {name!r}; expected one of "
            f"{', '.join(BUILTIN_WAYPOINTS)} or a waypoint CSV file"
        )
    return np.array(BUILTIN_WAYPOINTS[name], dtype=float)


def load_waypoints_csv(file: str | FilePath, max_coordinate: float = 1e5) -> np.ndarray:
    """Read a waypoint CSV with header ``x,y`` and one waypoint per line (m).

    Blank lines are skipped. Every problem raises :class:`InputError` naming
    the file and line.
    """
    path = FilePath(file)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such waypoint file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, expected a waypoint CSV file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if b"\x00" in raw:
        raise InputError(f"{path}: binary file, expected CSV text with header x,y")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text, expected CSV with header x,y") from None
    rows = [(n, r) for n, r in enumerate(csv.reader(io.StringIO(text)), start=1) if any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{path}: empty file, expected a header x,y and waypoints")
    line, header = rows[0]
    if [c.strip().lower() for c in header] != ["x", "y"]:
        raise InputError(f"{path}:{line}: expected the header x,y, got {','.join(header)!r}")
    points = []
    for line, row in rows[1:]:
        if len(row) != 2:
            raise InputError(f"{path}:{line}: expected 2 values x,y, got {len(row)}")
        values = []
        for name, cell in zip(("x", "y"), row):
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f"{path}:{line}: {name} is not a number: {cell.strip()!r}") from None
            if not math.isfinite(value):
                raise InputError(f"{path}:{line}: {name} must be finite, got {cell.strip()!r}")
            if abs(value) > max_coordinate:
                raise InputError(
                    f"{path}:{line}: {name} = {value:g} m is beyond +/-{max_coordinate:g} m"
                )
            values.append(value)
        points.append(values)
    if len(points) < 2:
        raise InputError(f"{path}: expected at least 2 waypoints, got {len(points)}")
    return np.array(points, dtype=float)


def resolve_waypoints(path: str) -> tuple[str, np.ndarray]:
    """A ``--path`` value (built-in name or CSV file) as ``(label, waypoints)``."""
    if path in BUILTIN_WAYPOINTS:
        return path, builtin_waypoints(path)
    candidate = FilePath(path)
    if candidate.suffix.lower() == ".csv" or candidate.exists():
        return candidate.stem, load_waypoints_csv(candidate)
    return path, builtin_waypoints(path)  # raises with the list of names


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs before its first step.

    Attributes
    ----------
    name : str
        Path label (built-in name or CSV file stem).
    settings : Settings
        The resolved configuration.
    centerline : Path
        The formation centre's path.
    formation : Formation
        Robot offsets.
    strategy : LeaderGraph
        Couplings and solve order.
    tracks : tuple of RobotTrack
        Each robot's offset path (to its goal sample) and speed profile.
    initial_states : ndarray, shape (n, 4)
        Start states: the formation placed at the path start, at rest.
    """

    name: str
    settings: Settings
    centerline: Path
    formation: Formation
    strategy: LeaderGraph
    tracks: tuple[RobotTrack, ...]
    initial_states: np.ndarray


def build_scenario(
    settings: Settings, path: str | np.ndarray = "straight", name: str | None = None
) -> Scenario:
    """Centerline, offset paths, speed profiles, formation and strategy of a run.

    Parameters
    ----------
    settings : Settings
        Resolved configuration.
    path : str or ndarray
        A built-in path name, a waypoint CSV file, or waypoints (n, 2) in m.
    name : str, optional
        Label of the path (defaults to the name or file stem).
    """
    if isinstance(path, str):
        label, waypoints = resolve_waypoints(path)
    else:
        label, waypoints = "waypoints", np.asarray(path, dtype=float)
    centerline = spline_path(waypoints, settings.path.ds, settings.path.spline_bc)
    formation = make_formation(settings.formation)
    strategy = make_strategy(settings)
    ds = settings.path.ds
    front = float(np.max(formation.offsets[:, 0]))
    tracks = []
    for along, lateral in formation.offsets:
        # the formation stops with its front row at the path end
        goal_index = len(centerline) - 1 - int(round((front - along) / ds))
        if goal_index < 1:
            raise InputError(
                f"path: {centerline.length:.2f} m is too short for a formation "
                f"{front - float(np.min(formation.offsets[:, 0])):.2f} m deep"
            )
        own = centerline.offset(lateral).truncated(goal_index)
        if not np.all(np.isfinite(own.curvature)):
            raise InputError(
                f"path: a turn is too sharp for the formation (radius below {abs(lateral):.2f} m)"
            )
        tracks.append(
            RobotTrack(
                path=own,
                speed=speed_profile(own.curvature, settings.speed, own.s),
                center_yaw=centerline.yaw[: goal_index + 1],
                center_curvature=centerline.curvature[: goal_index + 1],
                speed_cap=stop_cap(own.s, settings.speed.max_decel, settings.limits.v_max),
            )
        )
    yaw0 = float(centerline.yaw[0])
    start = np.array([centerline.x[0], centerline.y[0]])
    placed = start + path_to_global(formation.offsets, np.full(formation.size, yaw0))
    initial = np.column_stack([placed, np.full(formation.size, yaw0), np.zeros(formation.size)])
    return Scenario(
        name=name or label,
        settings=settings,
        centerline=centerline,
        formation=formation,
        strategy=strategy,
        tracks=tuple(tracks),
        initial_states=initial,
    )
