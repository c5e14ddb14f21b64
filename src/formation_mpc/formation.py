"""Formation geometry: robot offsets in the path frame, side pairs, curvature relaxation.

Offsets are ``(along, lateral)`` in metres from the formation centre: along is
positive ahead, lateral positive to the left of the path tangent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.config import FormationSettings
from formation_mpc.errors import InputError


@dataclass(frozen=True)
class Formation:
    """Robot offsets and the pairs whose distance the paper measures.

    Attributes
    ----------
    offsets : ndarray, shape (n, 2)
        ``(along, lateral)`` offset of each robot from the formation centre (m).
    side_pairs : tuple of (int, int)
        Neighbouring pairs whose distance should equal their nominal distance.
    """

    offsets: np.ndarray
    side_pairs: tuple[tuple[int, int], ...]

    @property
    def size(self) -> int:
        """Number of robots."""
        return int(self.offsets.shape[0])

    def nominal_distance(self, i: int, j: int) -> float:
        """Distance robots ``i`` and ``j`` should keep (m)."""
        return float(np.hypot(*(self.offsets[i] - self.offsets[j])))

    def relative_offset(self, i: int, j: int) -> np.ndarray:
        """Offset of robot ``i`` from robot ``j`` in the path frame (m)."""
        return self.offsets[i] - self.offsets[j]


def square_formation(spacing: float = 0.5) -> Formation:
    """The paper's 2x2 square: 0 front-left, 1 front-right, 2 rear-left, 3 rear-right."""
    h = 0.5 * spacing
    offsets = np.array([[h, h], [h, -h], [-h, h], [-h, -h]])
    return Formation(offsets=offsets, side_pairs=((0, 1), (2, 3), (0, 2), (1, 3)))


def make_formation(settings: FormationSettings) -> Formation:
    """The formation named by ``settings.shape``."""
    if settings.shape == "square":
        return square_formation(settings.spacing)
    raise InputError(f"formation.shape: unknown formation {settings.shape!r}")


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
