"""Formation geometry: robot offsets in the path frame, neighbour pairs, curvature relaxation.

Offsets are ``(along, lateral)`` in metres from the formation centre: along is
positive ahead, lateral positive to the left of the path tangent.

Shapes: ``square`` (the paper's 2x2, side ``spacing``), ``grid:RxC:SPACING``
(``R`` rows front to back, ``C`` columns left to right, robots numbered row by
row from the front-left), or a TOML file with ``offsets = [[along, lateral], ...]`` and,
optionally, ``radii = [...]``: each robot's body radius (m) where robots differ.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from itertools import combinations
from pathlib import Path

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.settings.spec import PLAIN_DECIMAL

_GRID = re.compile(r"grid:(\d{1,9})x(\d{1,9})(?::([^:]*))?", re.ASCII)
MAX_ROBOTS = 2000
"""Largest team a formation may have."""


@dataclass(frozen=True)
class Formation:
    """Robot offsets and the pairs whose distance the formation deviation measures.

    Attributes
    ----------
    offsets : ndarray, shape (n, 2)
        ``(along, lateral)`` offset of each robot from the formation centre (m).
    side_pairs : tuple of (int, int)
        Neighbouring pairs (the square's four sides; a grid's row and column
        neighbours; in a formation file, pairs closer than 1.5 times the
        smallest spacing).
    name : str
        How the formation was named.
    radii : ndarray, shape (n,), or None
        Body radius of each robot (m) when a formation file gives them; None
        for every robot of ``robot.radius_m``.
    """

    offsets: np.ndarray
    side_pairs: tuple[tuple[int, int], ...]
    name: str = "square"
    radii: np.ndarray | None = None

    @property
    def size(self) -> int:
        """Number of robots."""
        return int(self.offsets.shape[0])

    @property
    def all_pairs(self) -> tuple[tuple[int, int], ...]:
        """Every pair of robots (sides and diagonals)."""
        return tuple(combinations(range(self.size), 2))

    @property
    def row_spacing(self) -> float:
        """Smallest along-track distance between two rows (m); 0 for a single row."""
        along = sorted(set(np.round(self.offsets[:, 0], 9).tolist()))  # np.unique's values, in Python
        return min(b - a for a, b in zip(along, along[1:], strict=False)) if len(along) > 1 else 0.0

    def nominal_distance(self, i: int, j: int) -> float:
        """Distance robots ``i`` and ``j`` should keep (m)."""
        return float(np.hypot(*(self.offsets[i] - self.offsets[j])))

    def relative_offset(self, i: int, j: int) -> np.ndarray:
        """Offset of robot ``i`` from robot ``j`` in the path frame (m)."""
        return self.offsets[i] - self.offsets[j]

    def front_row(self, tolerance: float = 1e-6) -> tuple[int, ...]:
        """Robots whose along offset is the largest (the front row), left to right."""
        along, lateral = self.offsets[:, 0].tolist(), self.offsets[:, 1].tolist()  # the same floats
        front = max(along)
        members = [i for i in range(self.size) if along[i] >= front - tolerance]
        return tuple(sorted(members, key=lambda i: -lateral[i]))

    def ahead_in_column(self, i: int, tolerance: float = 1e-6) -> int | None:
        """The nearest robot ahead of ``i`` in its column (else the nearest robot ahead), or None."""
        along, lateral = self.offsets[:, 0].tolist(), self.offsets[:, 1].tolist()  # the same floats
        ahead = [j for j in range(self.size) if along[j] > along[i] + tolerance]
        if not ahead:
            return None
        return min(
            ahead,
            key=lambda j: (
                abs(lateral[j] - lateral[i]) > tolerance,
                along[j] - along[i],
                abs(lateral[j] - lateral[i]),
            ),
        )


def square_formation(spacing: float = 0.5) -> Formation:
    """The paper's 2x2 square: 0 front-left, 1 front-right, 2 rear-left, 3 rear-right."""
    h = 0.5 * spacing
    offsets = np.array([[h, h], [h, -h], [-h, h], [-h, -h]])
    return Formation(offsets=offsets, side_pairs=((0, 1), (2, 3), (0, 2), (1, 3)), name="square")


def grid_formation(rows: int, cols: int, spacing: float) -> Formation:
    """``rows`` x ``cols`` robots, ``spacing`` metres apart, numbered row by row from the front-left."""
    if rows < 1 or cols < 1 or rows * cols < 2:
        raise InputError(f"formation: a grid needs at least 2 robots, got {rows}x{cols}")
    if rows * cols > MAX_ROBOTS:
        raise InputError(
            f"formation: a grid of {rows}x{cols} is {rows * cols} robots, more than {MAX_ROBOTS}"
        )
    if not (np.isfinite(spacing) and 0 < spacing <= 100):
        raise InputError(f"formation: grid spacing must be in (0, 100] m, got {spacing}")
    offsets = np.array(
        [
            [((rows - 1) / 2 - r) * spacing, ((cols - 1) / 2 - c) * spacing]
            for r in range(rows)
            for c in range(cols)
        ]
    )
    pairs = []
    for r in range(rows):
        for c in range(cols):
            i = r * cols + c
            if c + 1 < cols:
                pairs.append((i, i + 1))
    for r in range(rows):
        for c in range(cols):
            i = r * cols + c
            if r + 1 < rows:
                pairs.append((i, i + cols))
    return Formation(offsets=offsets, side_pairs=tuple(pairs), name=f"grid:{rows}x{cols}:{spacing:g}")


def offsets_formation(offsets: np.ndarray, name: str = "file") -> Formation:
    """A formation from arbitrary offsets; neighbours are pairs closer than 1.5x the smallest spacing."""
    offsets = np.asarray(offsets, dtype=float)
    if offsets.ndim != 2 or offsets.shape[1] != 2 or offsets.shape[0] < 2:
        raise InputError(f"{name}: offsets must be a list of at least 2 [along, lateral] pairs")
    if offsets.shape[0] > MAX_ROBOTS:
        raise InputError(f"{name}: {offsets.shape[0]} robots, more than {MAX_ROBOTS}")
    if not np.all(np.isfinite(offsets)) or np.max(np.abs(offsets)) > 100:
        raise InputError(f"{name}: offsets must be finite numbers within +/-100 m")
    pairs = tuple(combinations(range(offsets.shape[0]), 2))
    first, second = np.triu_indices(offsets.shape[0], 1)
    dist = np.hypot(*(offsets[first] - offsets[second]).T)
    if np.min(dist) < 0.05:
        i, j = pairs[int(np.argmin(dist))]
        raise InputError(f"{name}: robots {i} and {j} are {np.min(dist):.3f} m apart, closer than 0.05 m")
    smallest = float(np.min(dist))
    side = tuple(p for p, d in zip(pairs, dist, strict=True) if d < 1.5 * smallest)
    centred = offsets - offsets.mean(axis=0)
    return Formation(offsets=centred, side_pairs=side, name=name)


def load_formation_toml(path: str | Path) -> Formation:
    """A formation file: TOML with ``offsets = [[along, lateral], ...]`` and optional ``radii`` in metres."""
    from formation_mpc.settings.schema import load_toml

    data = load_toml(Path(path), what="formation file")
    if "offsets" not in data or set(data) - {"offsets", "radii"}:
        extra = sorted(set(data) - {"offsets", "radii"})
        what = f"unknown key {extra[0]!r}" if extra else "no 'offsets' list"
        raise InputError(
            f"{path}: {what}; expected offsets = [[along, lateral], ...] and optionally radii = [...]"
        )
    rows = data["offsets"]
    if not isinstance(rows, list) or not all(
        isinstance(r, list)
        and len(r) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)
        for r in rows
    ):
        raise InputError(f"{path}: offsets must be a list of [along, lateral] number pairs (m)")
    formation = offsets_formation(np.array(rows, dtype=float), name=str(path))
    if "radii" not in data:
        return formation
    radii = data["radii"]
    if not isinstance(radii, list) or len(radii) != len(rows) or not all(
        isinstance(r, (int, float)) and not isinstance(r, bool) and 0 < r <= 5 for r in radii
    ):
        raise InputError(f"{path}: radii must be a list of {len(rows)} body radii in (0, 5] m, one a robot")
    return replace(formation, radii=np.array(radii, dtype=float))


def make_formation(shape: str, spacing: float = 0.5) -> Formation:
    """The formation named by ``shape``: ``square``, ``grid:RxC[:SPACING]`` or a TOML file."""
    if not isinstance(shape, str) or not shape.strip():
        raise InputError(f"formation.shape: expected square, grid:RxC:SPACING or a TOML file, got {shape!r}")
    if shape == "square":
        return square_formation(spacing)
    match = _GRID.fullmatch(shape)
    if match:
        rows, cols = int(match.group(1)), int(match.group(2))
        text = match.group(3)
        if text is not None and not PLAIN_DECIMAL.fullmatch(text):
            raise InputError(f"formation: bad grid spacing in {shape!r}: expected a plain decimal number (m)")
        return grid_formation(rows, cols, float(text) if text is not None else spacing)
    if shape.startswith("grid"):
        raise InputError(f"formation: expected grid:RxC:SPACING (e.g. grid:3x2:0.5), got {shape!r}")
    if shape.endswith(".toml") or Path(shape).exists():
        return load_formation_toml(shape)
    raise InputError(f"formation: expected square, grid:RxC:SPACING or a TOML file, got {shape!r}")


def relax_offset(offset: np.ndarray, curvature: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """Curvature-relaxed offset (eqs. 20-21): ``(dx (1 + kappa sx), dy (1 + kappa sy))``.

    Parameters
    ----------
    offset : ndarray, shape (2,)
        ``(along, lateral)`` offset in the path frame (m).
    curvature : ndarray, shape (T,)
        Signed curvature at each horizon step (1/m).
    sx, sy : float
        Sensitivities (m).

    Returns
    -------
    ndarray, shape (T, 2)
    """
    kappa = np.asarray(curvature, dtype=float)
    return np.column_stack([offset[0] * (1.0 + kappa * sx), offset[1] * (1.0 + kappa * sy)])


def path_to_global(offset_path_frame: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate ``(along, lateral)`` offsets (T, 2) by the path heading ``yaw`` (T,) into x, y."""
    c, s = np.cos(yaw), np.sin(yaw)
    along, lateral = offset_path_frame[:, 0], offset_path_frame[:, 1]
    return np.column_stack([c * along - s * lateral, s * along + c * lateral])
