"""Separation constraints: each robot's predicted positions kept clear of its neighbours' predictions.

For robot ``i`` and a nearby robot ``j`` at stage ``k`` (state ``x_{k+1}``), with
``p_i``, ``p_j`` their shared predicted positions, the half-plane through the
midpoint ``m = (p_i + p_j) / 2`` with normal ``n = (p_i - p_j) / |p_i - p_j|``,
moved ``d / 2`` towards ``p_i``, is a linearized separating constraint
(buffered Voronoi cells):

    n . (x_{k+1}[:2] - m) >= d / 2,   that is   [-n, 0, 0] @ x_{k+1} <= -n . m - d / 2,

with ``d = 2 robot.radius_m + safety.margin_m``. When both robots keep to their
half-planes of the same pair of predictions, their centres stay at least ``d``
apart. The rows are soft (:class:`~formation_mpc.qp.problem.StateInequalities`,
an exact L1 penalty), so a QP whose robot cannot get clear in time stays
feasible and is pushed out as hard as the penalty allows.

A row is only made where it could matter: at stages where the predicted
centres are closer than ``d + ACTIVATION_M``; elsewhere the row is absent.
At most ``MAX_NEIGHBOURS`` (:mod:`formation_mpc.core.separation_kernel`) neighbours get rows, the
closest first.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.qp.condense import NO_BOUND
from formation_mpc.qp.problem import STATE_SIZE, StateInequalities

ACTIVATION_M = 0.1
"""Rows appear at stages where predicted centres are closer than ``d`` plus this (m)."""
SEPARATION_L1 = 1e5
"""Price of a metre of intrusion into the separation (per stage): the exact penalty."""
SEPARATION_QUADRATIC = 1e3
"""Price of a squared metre of intrusion (keeps the Hessian definite)."""


def separation_rows(
    own: np.ndarray, others: np.ndarray, min_distance_m: float, activation_m: float = ACTIVATION_M
) -> StateInequalities:
    """The separating half-planes of one robot against its neighbours' predictions.

    Parameters
    ----------
    own : ndarray, shape (T, 2)
        The robot's predicted positions at stages ``1 .. T`` (m).
    others : ndarray, shape (K, T, 2)
        Each neighbour's predicted positions at the same stages (m).
    min_distance_m : float
        Required distance ``d`` between centres (m).
    activation_m : float
        Rows only where the predicted gap is below ``d + activation_m`` (m).

    Returns
    -------
    StateInequalities
        ``K`` rows per stage (absent ones bounded by :data:`NO_BOUND`).
    """
    horizon = own.shape[0]
    diff = own[None, :, :] - others  # (K, T, 2)
    gap = np.hypot(diff[..., 0], diff[..., 1])
    # coincident predictions: any normal separates; take +x
    safe = np.where(gap > 1e-9, gap, 1.0)
    normal = np.where((gap > 1e-9)[..., None], diff / safe[..., None], np.array([1.0, 0.0]))
    mid = 0.5 * (own[None, :, :] + others)
    rows = np.zeros((horizon, others.shape[0], STATE_SIZE))
    rows[:, :, :2] = -normal.transpose(1, 0, 2)
    upper = (-np.sum(normal * mid, axis=-1) - 0.5 * min_distance_m).T
    upper = np.where(gap.T < min_distance_m + activation_m, upper, NO_BOUND)
    return StateInequalities(rows, upper, SEPARATION_L1, SEPARATION_QUADRATIC)


def candidate_pairs(positions: np.ndarray, radius_m: float) -> list[np.ndarray]:
    """For each robot, the others within ``radius_m`` of it (m), from positions (n, 2).

    A k-d tree keeps this ``O(n log n)`` for large teams.
    """
    from scipy.spatial import cKDTree

    n = positions.shape[0]
    near: list[list[int]] = [[] for _ in range(n)]
    for i, j in cKDTree(positions).query_pairs(radius_m, output_type="ndarray"):
        near[i].append(int(j))
        near[j].append(int(i))
    return [np.array(sorted(v), dtype=np.int64) for v in near]
