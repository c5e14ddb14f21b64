"""Scenarios: built-in warehouse paths, waypoint CSV files, and the scenario built from them."""

from __future__ import annotations

import csv
import math
import os
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path as FilePath

import numpy as np

from formation_mpc.errors import InputError, did_you_mean
from formation_mpc.settings.schema import (
    PathSettings,
    Settings,
    SpeedSettings,
    read_text_file,
    validate,
    warn_about,
)
from formation_mpc.settings.spec import PLAIN_DECIMAL
from formation_mpc.world.bodies import body_radii, check_formation_fits
from formation_mpc.world.formation import Formation, make_formation, path_to_global
from formation_mpc.world.memo import pure_cache
from formation_mpc.world.obstacles import World, check_paths_clear
from formation_mpc.world.path import Path, polyline_stray, sharp_turns, spline_path
from formation_mpc.world.speed import scripts_speed_profile, speed_profile, stop_cap
from formation_mpc.world.strategies import LeaderGraph, make_strategy
from formation_mpc.world.track import RobotTrack

BUILTIN_WAYPOINTS: dict[str, list[tuple[float, float]]] = {
    # the authors' waypoints (m)
    "straight": [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0), (20.0, 0.0)],
    "turn": [(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (15.0, 0.0), (15.0, 2.0), (15.0, 5.0)],
    "curved": [(0.0, 0.0), (5.0, 2.0), (10.0, 0.0), (15.0, 2.0), (20.0, 0.0)],
    # a warehouse route: straight aisle, S-shaped lane change (2 m to the left),
    # a 90-degree turn of about 1.5 m radius into a cross aisle, straight run to the goal
    # (about 38 m)
    "composite": [
        (0.0, 0.0), (6.0, 0.0), (12.0, 0.0), (15.0, 1.0), (18.0, 2.0), (22.0, 2.0),
        (26.5, 2.0), (27.25, 2.2), (27.8, 2.75), (28.0, 3.5), (28.0, 7.0), (28.0, 12.0),
    ],
}
PAPER_PATHS = ("straight", "turn", "curved")
MAX_WAYPOINT_FILE_BYTES = 10_000_000
"""Largest waypoint file read (bytes): far more than the most waypoints a path may need."""


def path_names() -> tuple[str, ...]:
    """Names of the built-in paths."""
    return tuple(BUILTIN_WAYPOINTS)


def builtin_waypoints(name: str) -> np.ndarray:
    """Waypoints (n, 2) of a built-in path (m)."""
    if name not in BUILTIN_WAYPOINTS:
        raise InputError(
            f"path: unknown built-in path {name!r}; expected one of "
            f"{', '.join(BUILTIN_WAYPOINTS)} or a waypoint CSV file"
            + did_you_mean(name, list(BUILTIN_WAYPOINTS))
        )
    return np.array(BUILTIN_WAYPOINTS[name], dtype=float)


class WaypointWarning(UserWarning):
    """Waypoints were repaired (an exact repeat dropped); the message says which and where."""


def load_waypoints_csv(file: str | os.PathLike[str], max_coordinate: float = 1e5) -> np.ndarray:
    """Read a waypoint CSV with header ``x,y`` and one waypoint per line (m).

    Blank lines are skipped; exact consecutive repeats are dropped with a
    :class:`WaypointWarning` (see :func:`clean_waypoints`).

    Parameters
    ----------
    file : str or path-like
        The CSV file.
    max_coordinate : float
        Largest coordinate magnitude accepted (m).

    Returns
    -------
    ndarray, shape (n, 2)
        The cleaned waypoints (m).

    Raises
    ------
    InputError
        For a missing, unreadable, empty, binary or non-UTF-8 file, a wrong
        header, a line without exactly two numbers, a non-finite or absurdly
        large coordinate, fewer than two distinct waypoints, or a path that
        doubles back; the message names the file and line.
    """
    path = FilePath(file)
    text = read_text_file(path, "waypoint file", MAX_WAYPOINT_FILE_BYTES)
    try:
        # any line ending (\n, \r\n, a lone \r) ends a line, and line numbers count them all
        parsed = list(csv.reader(re.split(r"\r\n|\r|\n", text)))
    except csv.Error as exc:
        raise InputError(f"{path}: malformed CSV ({exc}), expected a header x,y and waypoints") from None
    rows = [(n, r) for n, r in enumerate(parsed, start=1) if any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{path}: empty file, expected a header x,y and waypoints")
    line, header = rows[0]
    if [c.strip().lower() for c in header] != ["x", "y"]:
        raise InputError(f"{path}:{line}: expected the header x,y, got {','.join(header)!r}")
    points = []
    lines = []
    for line, row in rows[1:]:
        if len(row) != 2:
            raise InputError(f"{path}:{line}: expected 2 values x,y, got {len(row)}")
        values = []
        for name, cell in zip(("x", "y"), row, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f"{path}:{line}: {name} is not a number: {cell.strip()!r}") from None
            if not math.isfinite(value):
                raise InputError(f"{path}:{line}: {name} must be finite, got {cell.strip()!r}")
            if not PLAIN_DECIMAL.fullmatch(cell.strip()):
                raise InputError(
                    f"{path}:{line}: {name} is not a plain decimal number (ASCII digits, '.', 'e'): "
                    f"{cell.strip()!r}"
                )
            if abs(value) > max_coordinate:
                raise InputError(
                    f"{path}:{line}: {name} = {value:g} m is beyond +/-{max_coordinate:g} m"
                )
            values.append(value)
        points.append(values)
        lines.append(line)
    if not points:
        raise InputError(f"{path}: expected at least 2 waypoints after the header x,y, got none")
    return clean_waypoints(np.array(points, dtype=float), source=str(path), lines=lines)


def clean_waypoints(
    waypoints: object,
    source: str = "waypoints",
    lines: list[int] | None = None,
    max_coordinate: float = 1e5,
    max_turn_deg: float = 170.0,
) -> np.ndarray:
    """Check waypoints and drop exact consecutive repeats, the only repair that is safe.

    Each dropped repeat is reported by a :class:`WaypointWarning` (use
    :func:`warnings.catch_warnings` to collect or silence them); everything
    else that is wrong raises.

    Parameters
    ----------
    waypoints : array-like, shape (n, 2)
        Waypoints (m).
    source : str
        Where they come from, for messages (a file name or ``"waypoints"``).
    lines : list of int, optional
        The file line of each waypoint, for messages; else waypoints are
        named by their 1-based position.
    max_coordinate : float
        Largest coordinate magnitude accepted (m).
    max_turn_deg : float
        Largest change of direction at a waypoint (deg); a sharper one
        doubles the path back on itself.

    Returns
    -------
    ndarray, shape (m, 2)
        The waypoints without consecutive repeats (m).

    Raises
    ------
    InputError
        For anything but an (n, 2) array of finite numbers within
        ``max_coordinate``, fewer than two distinct waypoints, or a path that
        doubles back.
    """
    pts = _as_points(waypoints, source)
    if lines is not None and len(lines) != len(pts):
        raise ValueError(f"lines: expected {len(pts)} line numbers, got {len(lines)}")  # a caller's bug
    where = _waypoint_names(source, lines)
    for i, (x, y) in enumerate(pts):
        if not (math.isfinite(x) and math.isfinite(y)):
            raise InputError(f"{where(i)}: coordinates must be finite numbers, got ({x}, {y})")
        if max(abs(x), abs(y)) > max_coordinate:
            raise InputError(f"{where(i)}: ({x:g}, {y:g}) m is beyond +/-{max_coordinate:g} m")
    keep = _without_repeats(pts, where)
    if len(keep) < 2:
        raise InputError(f"{source}: expected at least 2 distinct waypoints, got {len(keep)}")
    _check_turns(pts, keep, where, max_turn_deg)
    return pts[keep]


def _as_points(waypoints: object, source: str) -> np.ndarray:
    """``waypoints`` as an (n, 2) float array, after refusing text, booleans and any other shape."""
    try:
        raw = np.asarray(waypoints)
    except (TypeError, ValueError):
        raw = np.zeros(0)
    number = (int, float, np.integer, np.floating)
    if raw.dtype.kind in "USb" or (
        raw.dtype.kind == "O" and not all(isinstance(v, number) and not isinstance(v, bool) for v in raw.flat)
    ):  # text is not a coordinate: float("5_0") would read 50
        raise InputError(f"{source}: expected numbers (m) as waypoint coordinates, got {raw.dtype} values")
    try:
        pts = np.array(waypoints, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{source}: expected an (n, 2) array of waypoint coordinates (m), got {type(waypoints).__name__}"
        ) from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"{source}: expected an (n, 2) array of waypoints (x, y), got shape {pts.shape}")
    return pts


def _waypoint_names(source: str, lines: list[int] | None) -> Callable[[int], str]:
    """How messages name waypoint ``i``: its file line, else its 1-based position."""

    def where(i: int) -> str:
        if lines is not None:
            return f"{source}:{lines[i]}"
        return f"waypoint {i + 1}" if source == "waypoints" else f"{source}: waypoint {i + 1}"

    return where


def _without_repeats(pts: np.ndarray, where: Callable[[int], str]) -> list[int]:
    """Indices of the waypoints kept: each exact repeat of the one before dropped with a warning."""
    keep = [0]
    for i in range(1, len(pts)):
        if pts[i, 0] == pts[keep[-1], 0] and pts[i, 1] == pts[keep[-1], 1]:
            warnings.warn(
                f"{where(i)}: dropped waypoint ({pts[i, 0]:g}, {pts[i, 1]:g}), a repeat of the one before",
                WaypointWarning,
                stacklevel=3,  # the caller of clean_waypoints
            )
        else:
            keep.append(i)
    return keep


def _check_turns(pts: np.ndarray, keep: list[int], where: Callable[[int], str], max_turn_deg: float) -> None:
    """Refuse a path that turns by more than ``max_turn_deg`` (deg) at a kept waypoint: it doubles back."""
    for a, b, c in zip(keep, keep[1:], keep[2:], strict=False):
        before, after = pts[b] - pts[a], pts[c] - pts[b]
        cross = before[0] * after[1] - before[1] * after[0]
        turn = math.degrees(abs(math.atan2(cross, float(before @ after))))
        if turn > max_turn_deg:
            raise InputError(
                f"{where(b)}: the path doubles back at waypoint ({pts[b, 0]:g}, {pts[b, 1]:g}): it turns "
                f"by {turn:.0f} deg there, more than {max_turn_deg:g} deg"
            )


def resolve_waypoints(path: str | os.PathLike[str]) -> tuple[str, np.ndarray]:
    """A ``--path`` value (built-in name or CSV file) as ``(label, waypoints)``.

    The label is the built-in name or the file's stem; CSV waypoints are
    cleaned by :func:`clean_waypoints`.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a built-in name or a CSV file, got {type(path).__name__}")
    text = os.fspath(path)
    if not text.strip():
        raise InputError(
            f"path: expected one of {', '.join(BUILTIN_WAYPOINTS)} or a waypoint CSV file, got {text!r}"
        )
    if text in BUILTIN_WAYPOINTS:
        return text, builtin_waypoints(text)
    candidate = FilePath(text)
    if candidate.suffix.lower() == ".csv" or candidate.exists():
        return candidate.stem, load_waypoints_csv(candidate)
    return text, builtin_waypoints(text)  # raises with the list of names


class FormationWarning(UserWarning):
    """The formation is usable but closer than the safety margin asks; the message says which robots."""


def _formation_closeness(offsets: np.ndarray, name: str, radius_m: float, margin_m: float) -> str | None:
    """Refuse a formation whose robots' bodies overlap, whichever way it was given; its warning, if any.

    The same limit holds for ``square`` (its ``formation.spacing``), a grid
    and a formation file: every pair of robots at least two radii
    (``2 robot.radius_m``) apart, centre to centre, or the bodies overlap at
    rest. Closer than ``2 robot.radius_m + safety.margin_m`` is usable, with a
    :class:`FormationWarning` (whose message this returns; None for none): the
    separation the controller and the safety filter keep is then wider than
    the formation itself.

    Raises
    ------
    InputError
        Naming the two robots and their distance.
    """
    first, second = np.triu_indices(offsets.shape[0], 1)
    dist = np.hypot(*(offsets[first] - offsets[second]).T)
    worst = int(np.argmin(dist))
    i, j, d = int(first[worst]), int(second[worst]), float(dist[worst])
    touch = 2.0 * radius_m
    if d < touch:
        raise InputError(
            f"formation {name}: robots {i} and {j} are {d:.3g} m apart (centre to centre), "
            f"less than two robot radii (2 robot.radius_m = {touch:g} m): their bodies would overlap"
        )
    keep = touch + margin_m
    if d < keep:
        return (
            f"formation {name}: robots {i} and {j} are {d:.3g} m apart, less than "
            f"2 robot.radius_m + safety.margin_m = {keep:g} m: the separation kept between bodies is wider "
            "than the formation"
        )
    return None


def path_labels(paths: list[str], option: str = "paths") -> list[str]:
    """Row labels of a list of ``--paths`` values, all distinct.

    A built-in path is labelled by its name, a file by its stem; files whose
    stems clash (with each other or with a built-in name) are labelled by
    their path as given instead (``a/route.csv``, ``b/route.csv``).
    ``option`` names the list in messages (``"--paths"`` on the command line).

    Raises
    ------
    InputError
        For the same path listed twice.
    """
    texts = [os.fspath(p) for p in paths]
    stems = [t if t in BUILTIN_WAYPOINTS else FilePath(t).stem for t in texts]
    labels = [
        os.path.normpath(text) if stems.count(stem) > 1 and text not in BUILTIN_WAYPOINTS else stem
        for text, stem in zip(texts, stems, strict=True)
    ]
    for i, label in enumerate(labels):
        if labels.index(label) != i:
            first = texts[labels.index(label)]
            raise InputError(f"{option}: {first} and {texts[i]} are the same path, listed twice")
    return labels


def run_folder_name(strategy: str, label: str) -> str:
    """The folder of one run of a grid, ``STRATEGY_LABEL``, with every character but letters, digits,
    ``.``, ``_`` and ``-`` (a path separator, a space) written as ``-``."""
    return re.sub(r"[^A-Za-z0-9._-]", "-", f"{strategy}_{label}")


def checked_waypoints(
    settings: Settings, path: str | os.PathLike[str] | np.ndarray, name: str | None = None
) -> tuple[str, np.ndarray]:
    """The run's label and cleaned waypoints, checked against the formation they must carry.

    Parameters
    ----------
    settings : Settings
        Resolved configuration (path sampling and formation geometry).
    path : str, path-like or array-like
        A built-in path name, a waypoint CSV file, or waypoints (n, 2) in m.
    name : str, optional
        Label of the path; defaults to the built-in name, the file stem or
        ``"waypoints"``.

    Returns
    -------
    label : str
    waypoints : ndarray, shape (n, 2)
        Without consecutive repeats (m).

    Raises
    ------
    InputError
        For bad waypoints (see :func:`clean_waypoints` and
        :func:`~formation_mpc.world.path.spline_path`), a path shorter than the
        formation is deep, or a turn whose radius is at most the
        formation's half-width (the inner robots' offset paths would have a
        cusp and make them reverse).
    """
    _check_settings(settings)
    warn_about(settings)
    label, source, waypoints = _waypoints(path)
    formation = _formation(settings, waypoints, source)
    _warn_of(_path_findings(waypoints, source, *_check_keys(settings, formation)))
    return name or label, waypoints


def _check_settings(settings: Settings) -> None:
    """:func:`~formation_mpc.settings.schema.validate`, after refusing what is not :class:`Settings`."""
    if not isinstance(settings, Settings):
        raise InputError(f"settings: expected formation_mpc Settings, got {type(settings).__name__}")
    validate(settings)  # settings built in Python reach here without resolve_settings


def _waypoints(path: str | os.PathLike[str] | np.ndarray) -> tuple[str, str, np.ndarray]:
    """A run's path as ``(label, source, waypoints)``: a built-in name, a CSV file or waypoints (n, 2)."""
    if isinstance(path, (str, os.PathLike)):
        label, waypoints = resolve_waypoints(path)
        return label, os.fspath(path), waypoints
    return "waypoints", "waypoints", clean_waypoints(path, source="waypoints")


def _formation(settings: Settings, waypoints: np.ndarray, source: str) -> Formation:
    """The run's formation; when it cannot be made, the spline's own error first, as the checks run."""
    try:
        return make_formation(settings.formation.shape, settings.formation.spacing)
    except InputError:
        _checked_spline(waypoints, source, settings.path.ds, settings.path.spline_bc)
        raise


def _checked_spline(waypoints: np.ndarray, source: str, ds: float, spline_bc: str) -> Path:
    """:func:`~formation_mpc.world.path.spline_path` of the checks, its errors naming ``source``."""
    try:
        return spline_path(waypoints, ds, spline_bc)
    except InputError as exc:
        message = str(exc)
        if message.startswith("waypoints: ") and source != "waypoints":
            message = f"{source}: {message[len('waypoints: '):]}"
        raise InputError(message) from None


def _check_keys(settings: Settings, formation: Formation) -> tuple:
    """The arguments of :func:`_path_findings` after the waypoints and their source."""
    return (
        settings.path.ds, settings.path.spline_bc, formation.offsets, formation.name,
        settings.robot.radius_m, settings.safety.margin_m,
    )


class _Refused(Exception):
    """An :class:`InputError` of :func:`_path_findings` with the warnings found before it."""

    def __init__(self, error: InputError, found: tuple[tuple[str, str], ...]) -> None:
        super().__init__(str(error))
        self.error, self.found = error, found


_WARNINGS: dict[str, type[Warning]] = {}
"""The warning classes :func:`_path_findings` names (filled below, once the classes exist)."""


def _warn_of(found: tuple[tuple[str, str], ...] | _Refused) -> None:
    """Raise the warnings of :func:`_path_findings` (from the caller's caller), then its error if any."""
    pending = found.found if isinstance(found, _Refused) else found
    for kind, message in pending:
        warnings.warn(message, _WARNINGS[kind], stacklevel=3)
    if isinstance(found, _Refused):
        raise found.error from None


def _path_findings(*args: object) -> tuple[tuple[str, str], ...] | _Refused:
    """:func:`_path_checks`, its refusal returned with the warnings before it rather than raised."""
    try:
        return _path_checks(*args)
    except _Refused as refused:
        return refused


@pure_cache(maxsize=16)
def _path_checks(
    waypoints: np.ndarray,
    source: str,
    ds: float,
    spline_bc: str,
    offsets: np.ndarray,
    formation_name: str,
    radius_m: float,
    margin_m: float,
) -> tuple[tuple[str, str], ...]:
    """The checks of :func:`checked_waypoints` after the settings', as ``(warning class, message)``s.

    A cache of a pure function (:func:`~formation_mpc.world.memo.pure_cache`)
    of the cleaned waypoints (m), their ``source`` (for messages), the
    ``[path]`` spline, the formation's offsets (m) and name, ``robot.radius_m``
    and ``safety.margin_m`` (m): a sweep checks the same few paths for every
    run; the caller raises the warnings on every call. An error is raised as
    :class:`_Refused`, with the warnings found before it (nothing is stored).
    """
    centerline = _checked_spline(waypoints, source, ds, spline_bc)
    close = _formation_closeness(offsets, formation_name, radius_m, margin_m)
    found = () if close is None else (("formation", close),)
    try:
        _check_path_fits(centerline, offsets, source, ds)
    except InputError as exc:
        raise _Refused(exc, found) from None
    strays_or_turns = path_warnings(centerline, waypoints, offsets, source)
    return found + tuple(("path", message) for message in strays_or_turns)


def _check_path_fits(centerline: Path, offsets: np.ndarray, source: str, ds: float) -> None:
    """Refuse a path shorter than the formation is deep, or with a turn no wider than its half-width."""
    depth = float(np.ptp(offsets[:, 0]))
    if centerline.length < depth + ds:
        raise InputError(
            f"{source}: the path is {centerline.length:.2f} m long, too short for a formation "
            f"{depth:.2f} m deep (it needs at least {depth + ds:.2f} m)"
        )
    # the offset path at lateral l has a cusp where kappa * l reaches 1
    bend = np.max(np.outer(centerline.curvature, offsets[:, 1]), axis=1)
    worst = int(np.argmax(bend))
    if bend[worst] >= 1.0:
        half_width = float(np.max(np.abs(offsets[:, 1])))
        raise InputError(
            f"{source}: the turn near s = {centerline.s[worst]:.2f} m "
            f"({centerline.x[worst]:.2f}, {centerline.y[worst]:.2f}) has a radius of "
            f"{1.0 / abs(centerline.curvature[worst]):.3f} m, not more than the formation's half-width "
            f"{half_width:.3f} m: the inner robots cannot follow it (smooth the turn or narrow the formation)"
        )


class PathWarning(UserWarning):
    """The path is usable but probably not what was meant, or too hard to follow; the message says where."""


STRAY_FLOOR_M = 0.1
"""A spline may stray this far from its waypoints' polyline without a warning (m)."""
HAIRPIN_TURN_DEG = 135.0
"""A turn by more than this (deg) ..."""
HAIRPIN_RADIUS_EXTENTS = 5.0
"""... at a radius below this many formation extents warns: the paper's square was seen to break there."""


def path_warnings(centerline: Path, waypoints: np.ndarray, offsets: np.ndarray, source: str) -> list[str]:
    """The messages of :class:`PathWarning` for a spline that strays from its waypoints or turns too tightly.

    * The spline strays from the polyline through the waypoints by more than
      ``STRAY_FLOOR_M`` and by more than the waypoints near it are apart:
      closely spaced waypoints make a cubic spline overshoot (a line whose
      waypoints stay within 2 cm can swing 0.45 m off it).
    * It turns one way by more than ``HAIRPIN_TURN_DEG`` at a radius below
      ``HAIRPIN_RADIUS_EXTENTS`` times the formation's extent (its larger
      side): in semicircular hairpins the 0.5 m square broke with the
      single leader up to a 1.6 m radius and with the dual leader up to 2 m
      (it timed out at 2.5 m), while the turn path's 90-degree corner of
      0.8 m radius is taken.
    """
    found = []
    spacing = 0.25 * float(np.min(np.diff(centerline.s)))
    distance, leg = polyline_stray(waypoints, centerline.points, spacing)
    chord = np.hypot(*np.diff(waypoints, axis=0).T)
    nearby = np.minimum.reduce([chord[np.clip(leg + k, 0, chord.size - 1)] for k in (-1, 0, 1)])
    excess = distance - np.maximum(STRAY_FLOOR_M, nearby)
    worst = int(np.argmax(excess))
    if excess[worst] > 0:
        found.append(
            f"{source}: the spline strays {distance[worst]:.2f} m from the waypoints' polyline near s = "
            f"{centerline.s[worst]:.2f} m ({centerline.x[worst]:.2f}, {centerline.y[worst]:.2f}), farther "
            f"than the waypoints there are apart ({nearby[worst]:.2f} m): closely spaced waypoints make the "
            "spline overshoot; drop or respace them"
        )
    extent = float(max(np.ptp(offsets[:, 0]), np.ptp(offsets[:, 1])))
    radius = HAIRPIN_RADIUS_EXTENTS * extent
    for first, last, turn in sharp_turns(centerline, radius):
        if abs(np.degrees(turn)) > HAIRPIN_TURN_DEG:
            tightest = 1.0 / float(np.max(np.abs(centerline.curvature[first : last + 1])))
            found.append(
                f"{source}: the path turns by {abs(np.degrees(turn)):.0f} deg between s = "
                f"{centerline.s[first]:.2f} and {centerline.s[last]:.2f} m at a radius down to "
                f"{tightest:.2f} m, under {radius:.2f} m ({HAIRPIN_RADIUS_EXTENTS:g} times the formation's "
                f"{extent:.2f} m extent): the 0.5 m square breaks in hairpins up to a 2 m radius; "
                "widen the turn"
            )
            break
    return found


_WARNINGS.update(formation=FormationWarning, path=PathWarning)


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
    world : World or None
        Racks and arena the bodies must not touch (``--world``), or None.
    """

    name: str
    settings: Settings
    centerline: Path
    formation: Formation
    strategy: LeaderGraph
    tracks: tuple[RobotTrack, ...]
    initial_states: np.ndarray
    world: World | None = None


def rigid_offset_path(centerline: Path, along: float, lateral: float) -> Path:
    """The centerline moved by the offset ``(along, lateral)`` turned by its heading at each sample.

    Dual-Leader.py, ``run_formation_simulation``: ``x_offset = cos(yaw) dx -
    sin(yaw) dy``, ``y_offset = sin(yaw) dx + cos(yaw) dy`` on every sample,
    so a rear robot's path lies ``along`` metres behind along the path. The
    samples keep the centerline's heading; the curvature is that of the
    lateral offset curve, ``kappa / (1 - kappa lateral)``, and ``s`` the
    moved samples' chord lengths.
    """
    moved = path_to_global(np.tile([along, lateral], (len(centerline), 1)), centerline.yaw)
    sideways = centerline.offset(lateral)
    x = centerline.x + moved[:, 0]
    y = centerline.y + moved[:, 1]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return Path(x=x, y=y, yaw=centerline.yaw.copy(), curvature=sideways.curvature, s=s)


def build_scenario(
    settings: Settings,
    path: str | np.ndarray = "straight",
    name: str | None = None,
    world: World | None = None,
    *,
    settings_checked: bool = False,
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
    world : World, optional
        Racks and arena; a path along which a body would touch them is refused.
    settings_checked : bool
        True when ``settings`` passed :func:`~formation_mpc.settings.schema.validate`
        already (as those of ``resolve_settings`` have): they are not checked
        again. Every check of the path and the formation runs either way.
    """
    if not settings_checked:
        _check_settings(settings)
    warn_about(settings)
    label, source, waypoints = _waypoints(path)
    formation = _formation(settings, waypoints, source)
    _warn_of(_path_findings(waypoints, source, *_check_keys(settings, formation)))
    p = settings.path
    line, tables, initial = _scenario_tables(
        waypoints, p, formation.offsets, formation.radii, formation.name,
        settings.robot.radius_m, settings.formation.offset_paths, settings.speed, settings.limits.v_max,
    )
    tracks = tuple(
        RobotTrack(path=Path(*rows[:5]), speed=rows[5], center_yaw=rows[6], center_curvature=rows[7],
                   speed_cap=rows[8])
        for rows in tables
    )
    if world is not None:
        radii = body_radii(formation, settings.robot.radius_m)
        check_paths_clear(
            world, [np.column_stack([t.path.x, t.path.y]) for t in tracks], radii, [t.path.s for t in tracks]
        )
    return Scenario(
        name=name or label,
        settings=settings,
        centerline=Path(*line),
        formation=formation,
        strategy=make_strategy(settings, formation),
        tracks=tracks,
        initial_states=initial,
        world=world,
    )


@pure_cache(maxsize=8)
def _scenario_tables(
    waypoints: np.ndarray,
    path: PathSettings,
    offsets: np.ndarray,
    radii: np.ndarray | None,
    formation_name: str,
    radius_m: float,
    offset_paths: str,
    speed_settings: SpeedSettings,
    v_max: float,
) -> tuple[np.ndarray, tuple[np.ndarray, ...], np.ndarray]:
    """The centerline's rows ``x, y, yaw, curvature, s`` (5, N), each robot's track (9, N_i) and the start
    states (n, 4).

    A track's rows are its path's ``x, y, yaw, curvature, s``, then its speed,
    the centre's yaw and curvature and its speed cap (:data:`TrackTables`,
    stacked): a run's scenario takes a fresh copy of each table, its arrays
    are their rows.

    A cache of a pure function (:func:`~formation_mpc.world.memo.pure_cache`)
    of checked waypoints (m), the ``[path]`` section (its sampling), the formation's
    offsets (n, 2) and radii (m, None for ``robot.radius_m``) and name,
    ``formation.offset_paths``, the ``[speed]`` section and ``limits.v_max``
    (m/s), for :func:`build_scenario`: the formation placed at the path start,
    at rest, and refused when its bodies overlap.

    Raises
    ------
    InputError
        For a path too short or a turn too sharp for the formation
        (:func:`_track_tables`), or bodies that overlap.
    """
    centerline = spline_path(waypoints, path.ds, path.spline_bc, sampling=path.sampling)
    tables = _track_tables(waypoints, path, offsets, offset_paths, speed_settings, v_max)
    size = offsets.shape[0]
    yaw0 = float(centerline.yaw[0])
    start = np.array([centerline.x[0], centerline.y[0]])
    placed = start + path_to_global(offsets, np.full(size, yaw0))
    initial = np.column_stack([placed, np.full(size, yaw0), np.zeros(size)])
    formation = Formation(offsets=offsets, side_pairs=(), name=formation_name, radii=radii)
    check_formation_fits(formation, body_radii(formation, radius_m), f"formation {formation_name}")
    line = np.vstack([centerline.x, centerline.y, centerline.yaw, centerline.curvature, centerline.s])
    stacked = tuple(np.vstack([*own, speed, yaw, kappa, cap]) for own, speed, yaw, kappa, cap in tables)
    return line, stacked, initial


TrackTables = tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""A robot's track as arrays: its path's ``(x, y, yaw, curvature, s)``, speed, centre yaw and curvature,
speed cap (see :class:`~formation_mpc.world.track.RobotTrack`)."""


@pure_cache(maxsize=8)
def _track_tables(
    waypoints: np.ndarray,
    path: PathSettings,
    offsets: np.ndarray,
    offset_paths: str,
    speed_settings: SpeedSettings,
    v_max: float,
) -> tuple[TrackTables, ...]:
    """Each robot's :data:`TrackTables` along the centerline of :func:`spline_path` (for build_scenario).

    A cache of a pure function (:func:`~formation_mpc.world.memo.pure_cache`)
    of checked waypoints (m), the ``[path]`` section (its sampling), the formation
    offsets (n, 2) (m), ``formation.offset_paths``, the ``[speed]`` section
    and ``limits.v_max`` (m/s): a sweep builds the same tracks for every run.

    Raises
    ------
    InputError
        For a path too short for the formation, or a turn too sharp for it.
    """
    ds = path.ds
    centerline = spline_path(waypoints, ds, path.spline_bc, sampling=path.sampling)
    front = float(np.max(offsets[:, 0]))
    centre = offsets.mean(axis=0)
    tracks = []
    for along, lateral in offsets:
        # the formation stops with its front row at the path end
        goal_index = len(centerline) - 1 - int(round((front - along) / ds))
        if goal_index < 1:
            raise InputError(
                f"path: {centerline.length:.2f} m is too short for a formation "
                f"{front - float(np.min(offsets[:, 0])):.2f} m deep"
            )
        if offset_paths == "rigid":
            goal_index = len(centerline) - 1
            own = rigid_offset_path(centerline, along, lateral)
        elif offset_paths == "lateral-full":
            goal_index = len(centerline) - 1
            own = centerline.offset(lateral)
        else:
            own = centerline.offset(lateral).truncated(goal_index)
        if not np.all(np.isfinite(own.curvature)):
            raise InputError(
                f"path: a turn is too sharp for the formation (radius below {abs(lateral):.2f} m)"
            )
        if speed_settings.profile == "scripts":
            centre_distance = float(np.hypot(along - centre[0], lateral - centre[1]))
            curvature = centerline.curvature[: goal_index + 1]
            speed = scripts_speed_profile(curvature, centre_distance, speed_settings)
        else:
            speed = speed_profile(own.curvature, speed_settings, own.s)
        tracks.append((
            (own.x, own.y, own.yaw, own.curvature, own.s),
            speed,
            centerline.yaw[: goal_index + 1],
            centerline.curvature[: goal_index + 1],
            stop_cap(own.s, speed_settings.max_decel, v_max),
        ))
    return tuple(tracks)
