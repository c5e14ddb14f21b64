"""Separation rows in compiled code: :func:`formation_mpc.control.separation.separation_rows` for one robot.

Neighbours are the robots within ``reach`` of the robot's measured position
(checked against every robot, ``O(n)`` per robot), of which those whose
predictions come within ``d + activation`` at some stage get rows, at most
``MAX_NEIGHBOURS``, the closest first, exactly as
:meth:`formation_mpc.control.team.TeamPlanner.separation` selects them.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.separation import MAX_NEIGHBOURS
from formation_mpc.core.jit import njit

NO_BOUND = 1e30


@njit
def fill_separation(i: int, measured: np.ndarray, preds: np.ndarray, sep: np.ndarray) -> tuple:
    """Robot ``i``'s separation rows ``(rows (T, c, 4), upper (T, c))``; ``c = 0`` when none apply.

    ``sep = [d, activation, reach]`` (m).
    """
    n = measured.shape[0]
    horizon = preds.shape[1] - 1
    d, activation, reach = sep[0], sep[1], sep[2]
    gaps = np.empty(n)
    chosen = np.empty(n, dtype=np.int64)
    count = 0
    for j in range(n):
        if j == i:
            continue
        dx = measured[j, 0] - measured[i, 0]
        dy = measured[j, 1] - measured[i, 1]
        if dx * dx + dy * dy > reach * reach:
            continue
        best = np.inf
        for k in range(horizon):
            g = np.hypot(preds[i, k + 1, 0] - preds[j, k + 1, 0], preds[i, k + 1, 1] - preds[j, k + 1, 1])
            best = min(best, g)
        if best < d + activation:
            gaps[count] = best
            chosen[count] = j
            count += 1
    order = np.argsort(gaps[:count], kind="mergesort")  # closest first, ties by index
    c = min(count, MAX_NEIGHBOURS)
    rows = np.zeros((horizon, c, 4))
    upper = np.full((horizon, c), NO_BOUND)
    for col in range(c):
        j = chosen[order[col]]
        for k in range(horizon):
            dx = preds[i, k + 1, 0] - preds[j, k + 1, 0]
            dy = preds[i, k + 1, 1] - preds[j, k + 1, 1]
            g = np.hypot(dx, dy)
            if g >= d + activation:
                continue
            nx, ny = (dx / g, dy / g) if g > 1e-9 else (1.0, 0.0)
            mx = 0.5 * (preds[i, k + 1, 0] + preds[j, k + 1, 0])
            my = 0.5 * (preds[i, k + 1, 1] + preds[j, k + 1, 1])
            rows[k, col, 0] = -nx
            rows[k, col, 1] = -ny
            upper[k, col] = -(nx * mx + ny * my) - 0.5 * d
    return rows, upper
