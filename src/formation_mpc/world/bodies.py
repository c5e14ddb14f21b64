"""Robot bodies: disc footprints, the distances they keep, and the check that a formation fits them.

Every robot is a disc of radius ``r_i`` (``robot.radius_m``, or per robot from
a formation file's ``radii``). Two bodies touch when their centres are closer
than ``r_i + r_j``; the safety layer keeps them ``r_i + r_j + margin`` apart.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.world.formation import Formation


def body_radii(formation: Formation, radius_m: float) -> np.ndarray:
    """Body radius of each robot (n,), m: the formation file's ``radii``, else ``radius_m`` for all."""
    if formation.radii is not None:
        return np.asarray(formation.radii, dtype=float).copy()
    return np.full(formation.size, float(radius_m))


def contact_distances(radii: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """Centre distance each pair must keep (n, n), m: ``r_i + r_j + margin``; 0 on the diagonal."""
    radii = np.asarray(radii, dtype=float)
    keep = radii[:, None] + radii[None, :] + margin_m
    np.fill_diagonal(keep, 0.0)
    return keep


def check_formation_fits(formation: Formation, radii: np.ndarray, source: str = "formation") -> None:
    """Refuse a formation whose bodies overlap at their nominal offsets.

    Raises
    ------
    InputError
        Naming the closest overlapping pair, its centre distance and what the
        bodies need (m).
    """
    keep = contact_distances(radii)
    worst, pair = np.inf, (0, 0)
    for i, j in formation.all_pairs:
        slack = formation.nominal_distance(i, j) - keep[i, j]
        if slack < worst:
            worst, pair = slack, (i, j)
    if worst < 0:
        i, j = pair
        raise InputError(
            f"{source}: robots {i} and {j} are {formation.nominal_distance(i, j):.3f} m apart, "
            f"but their bodies (radii {radii[i]:g} and {radii[j]:g} m) need {keep[i, j]:.3f} m"
        )
