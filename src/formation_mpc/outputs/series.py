"""Per-time series of a run that viewers and exports show: deviation, clearance, leader edges.

Pure numpy on a run's states; no plotting. Times are the log's ``t`` (``S + 1``
recorded states, the final one included).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formation_mpc.sim.contacts import clearances
from formation_mpc.sim.metrics import formation_deviation
from formation_mpc.world.bodies import body_radii


def max_deviation(states: np.ndarray, formation: Any) -> np.ndarray:
    """Largest side-pair formation deviation at each time (S + 1,), m."""
    return np.max(formation_deviation(states[:, :, :2], formation), axis=1)


def robot_radii(scenario: Any) -> np.ndarray:
    """Footprint radius of each robot (n,), m: the formation file's radii, else ``robot.radius_m``."""
    return body_radii(scenario.formation, scenario.settings.robot.radius_m)


def clearance(states: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Smallest surface-to-surface distance between two robot discs at each time (S + 1,), m.

    ``min over pairs (||p_i - p_j|| - r_i - r_j)`` (:func:`formation_mpc.sim.contacts.clearances`):
    negative when two footprints overlap (a contact). A team has at least two robots.
    """
    return np.min(clearances(states[:, :, :2], np.asarray(radii, dtype=float))[0], axis=1)


def leader_edges(scenario: Any, mode: str | None) -> list[tuple[int, int]]:
    """The leader graph's edges ``(follower, leader)`` in force for ``mode``.

    ``mode`` is a step's entry of ``RunLog.modes`` (``"single"`` or
    ``"dual"``): a hybrid run uses the graph of that name; any other run its
    own graph whatever the mode says.
    """
    from formation_mpc.world.strategies import dual_leader, single_leader

    graph = scenario.strategy
    if scenario.settings.strategy.name == "hybrid" and mode in ("single", "dual"):
        build = single_leader if mode == "single" else dual_leader
        graph = build(scenario.settings, scenario.formation)
    return sorted({(c.robot, c.other) for c in graph.couplings})
