"""Static obstacles: a world file of rectangular racks and the arena's bounds.

A world file is TOML::

    [arena]                 # optional: the bodies stay inside it
    x_min = -2.0
    x_max = 30.0
    y_min = -3.0
    y_max = 14.0

    [[racks]]               # any number of axis-aligned rectangles
    name = "rack A"         # optional
    x_min = 2.0
    x_max = 12.0
    y_min = 1.0
    y_max = 1.6

All coordinates in metres, in the same frame as the path's waypoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_mpc.errors import InputError

_BOX_KEYS = ("x_min", "x_max", "y_min", "y_max")


@dataclass(frozen=True)
class World:
    """Racks and arena of a warehouse.

    Attributes
    ----------
    racks : ndarray, shape (m, 4)
        ``x_min, y_min, x_max, y_max`` of each rack (m).
    names : tuple of str
        Name of each rack (``"rack k"`` when the file gives none).
    arena : ndarray, shape (4,), or None
        ``x_min, y_min, x_max, y_max`` of the arena (m); None for an unbounded floor.
    source : str
        Where the world came from (a file name), for messages.
    """

    racks: np.ndarray
    names: tuple[str, ...] = ()
    arena: np.ndarray | None = None
    source: str = "world"

    def describe(self, k: int) -> str:
        """``name (x a..b, y c..d)`` of rack ``k``."""
        x0, y0, x1, y1 = self.racks[k]
        return f"{self.names[k]} (x {x0:g}..{x1:g}, y {y0:g}..{y1:g})"


def _box(table: object, where: str) -> np.ndarray:
    if not isinstance(table, dict):
        raise InputError(f"{where}: expected a table with {', '.join(_BOX_KEYS)}")
    extra = sorted(set(table) - {*_BOX_KEYS, "name"})
    if extra:
        raise InputError(f"{where}: unknown key {extra[0]!r}; expected {', '.join(_BOX_KEYS)} and name")
    values = {}
    for key in _BOX_KEYS:
        value = table.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where}.{key}: expected a number (m), got {value!r}")
        if not math.isfinite(value) or abs(value) > 1e5:
            raise InputError(f"{where}.{key}: expected a finite coordinate within +/-1e5 m, got {value!r}")
        values[key] = float(value)
    for axis in ("x", "y"):
        if not values[f"{axis}_min"] < values[f"{axis}_max"]:
            raise InputError(
                f"{where}: {axis}_min = {values[f'{axis}_min']:g} must be below {axis}_max = "
                f"{values[f'{axis}_max']:g}"
            )
    return np.array([values["x_min"], values["y_min"], values["x_max"], values["y_max"]])


def world_from_dict(data: dict, source: str = "world") -> World:
    """A :class:`World` from the mapping a world file holds (see the module docstring)."""
    extra = sorted(set(data) - {"arena", "racks"})
    if extra:
        raise InputError(f"{source}: unknown key {extra[0]!r}; expected [arena] and [[racks]]")
    racks = data.get("racks", [])
    if not isinstance(racks, list):
        raise InputError(f"{source}: racks must be an array of tables ([[racks]])")
    if len(racks) > 10_000:
        raise InputError(f"{source}: at most 10000 racks, got {len(racks)}")
    boxes, names = [], []
    for k, rack in enumerate(racks):
        boxes.append(_box(rack, f"{source}: racks[{k}]"))
        name = rack.get("name", f"rack {k}")
        if not isinstance(name, str):
            raise InputError(f"{source}: racks[{k}].name: expected a string, got {name!r}")
        names.append(name)
    arena = _box(data["arena"], f"{source}: arena") if "arena" in data else None
    return World(
        racks=np.array(boxes, dtype=float).reshape(-1, 4), names=tuple(names), arena=arena, source=source
    )


def load_world(path: str | Path) -> World:
    """Read a world file; every problem is a one-line :class:`InputError` naming the file and key."""
    from formation_mpc.settings.schema import load_toml

    if not Path(path).is_file():
        what = "is a folder" if Path(path).is_dir() else "no such file"
        raise InputError(f"--world {path}: {what}, expected a world TOML file (racks, arena)")
    return world_from_dict(load_toml(Path(path)), source=str(path))


def rect_distance(points: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """Distance (m) of points (..., 2) from an axis-aligned rectangle ``x0, y0, x1, y1``; 0 inside."""
    points = np.asarray(points, dtype=float)
    dx = np.maximum(np.maximum(rect[0] - points[..., 0], points[..., 0] - rect[2]), 0.0)
    dy = np.maximum(np.maximum(rect[1] - points[..., 1], points[..., 1] - rect[3]), 0.0)
    return np.hypot(dx, dy)


def arena_slack(points: np.ndarray, arena: np.ndarray) -> np.ndarray:
    """Distance (m) of points (..., 2) inside the arena from its nearest wall; negative outside."""
    points = np.asarray(points, dtype=float)
    return np.minimum.reduce(
        [
            points[..., 0] - arena[0],
            arena[2] - points[..., 0],
            points[..., 1] - arena[1],
            arena[3] - points[..., 1],
        ]
    )


def check_paths_clear(world: World, paths: list[np.ndarray], radii: np.ndarray, s: list[np.ndarray]) -> None:
    """Refuse paths along which a robot's body would touch a rack or leave the arena.

    Parameters
    ----------
    world : World
    paths : list of ndarray, shape (S_i, 2)
        Each robot's offset path, the points its centre should follow (m).
    radii : ndarray, shape (n,)
        Body radii (m).
    s : list of ndarray, shape (S_i,)
        Arc length of each path's samples (m), for the message.

    Raises
    ------
    InputError
        One line naming the robot, the rack (or the arena), the point and the
        clearance that is missing.
    """
    for i, (points, s_i) in enumerate(zip(paths, s, strict=True)):
        body = f"robot {i}'s body (radius {radii[i]:g} m)"
        for k in range(world.racks.shape[0]):
            where = _first_touch(rect_distance(points, world.racks[k]) - radii[i], points, s_i)
            if where:
                raise InputError(
                    f"{world.source}: {world.describe(k)} blocks the path: {body} would touch it {where}"
                )
        if world.arena is not None:
            where = _first_touch(arena_slack(points, world.arena) - radii[i], points, s_i)
            if where:
                raise InputError(
                    f"{world.source}: the path leaves the arena: {body} would cross its bounds {where}"
                )


def _first_touch(gap: np.ndarray, points: np.ndarray, s: np.ndarray) -> str:
    """``"at s = ... m (x, y)"`` of the worst negative ``gap`` along a path, or ``""``."""
    worst = int(np.argmin(gap))
    if gap[worst] >= 0:
        return ""
    x, y = points[worst]
    return f"at s = {s[worst]:.2f} m ({x:.2f}, {y:.2f})"


def obstacle_half_planes(point: np.ndarray, world: World, keep_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear rows ``n . p <= b`` that keep a position ``p`` at least ``keep_m`` from every rack and wall.

    For each rack, the half-plane through the rack's point nearest to
    ``point``, facing ``point``, moved out by ``keep_m`` (a separating
    half-plane: every ``p`` satisfying it is ``keep_m`` clear of the rack);
    for each arena wall, the wall moved in by ``keep_m``. The same kind of rows
    as the MPC's separating constraints between robots, for a QP on the
    predicted positions.

    Parameters
    ----------
    point : ndarray, shape (2,)
        The position the planes are built around (m), e.g. a predicted position.
    world : World
    keep_m : float
        Distance to keep: body radius plus margin (m).

    Returns
    -------
    normals : ndarray, shape (k, 2)
    bounds : ndarray, shape (k,)
    """
    point = np.asarray(point, dtype=float)
    normals, bounds = [], []
    for rect in world.racks:
        nearest = np.clip(point, rect[:2], rect[2:])
        away = point - nearest
        norm = float(np.hypot(*away))
        if norm < 1e-12:  # inside: push out through the nearest face
            faces = np.array([point[0] - rect[0], rect[2] - point[0], point[1] - rect[1], rect[3] - point[1]])
            face = int(np.argmin(faces))
            away = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]][face])
            nearest = point + away * faces[face]
            norm = 1.0
        outward = away / norm
        normals.append(-outward)  # -outward . p <= -outward . nearest - keep
        bounds.append(float(-outward @ nearest - keep_m))
    if world.arena is not None:
        a = world.arena
        normals += [np.array([-1.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, -1.0]), np.array([0.0, 1.0])]
        bounds += [-(a[0] + keep_m), a[2] - keep_m, -(a[1] + keep_m), a[3] - keep_m]
    return np.array(normals, dtype=float).reshape(-1, 2), np.array(bounds, dtype=float)
