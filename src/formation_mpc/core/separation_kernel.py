"""Separation rows in compiled code: :func:`formation_mpc.control.separation.separation_rows` for one robot.

Neighbours are the robots within ``reach`` of the robot's measured position,
found through a grid of square cells at least ``reach`` wide
(:func:`neighbour_grid`, built once per team step, on the grid of
:mod:`formation_mpc.core.neighbour_grid` the safety filter's pair search shares), so a robot looks at the
robots of its own and the eight adjacent cells rather than at the whole team
(``O(n)`` for the team instead of ``O(n^2)``). Of those, the ones whose
predictions come within ``d + activation`` at some stage get rows, at most
``MAX_NEIGHBOURS``, the closest first (ties by index), exactly as
:meth:`formation_mpc.control.team.TeamPlanner.separation` selects them from
:func:`~formation_mpc.control.separation.candidate_pairs`.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit, njit_inline
from formation_mpc.core.neighbour_grid import cell_candidates, cell_grid

NO_BOUND = 1e30
SCAN_TEAM = 32
"""Teams up to this size skip the cells: each robot checks every other (``O(n)`` each, cheaper when small)."""

MAX_NEIGHBOURS = 8
"""At most this many neighbours get rows, the closest (smallest predicted gap) first."""


@njit
def neighbour_grid(measured: np.ndarray, reach: float) -> tuple:
    """The robots of ``measured`` (n, 4) in the cells of :func:`~formation_mpc.core.neighbour_grid.cell_grid`.

    Cells at least ``reach`` (m) wide; a team of at most :data:`SCAN_TEAM`
    robots gets none. Returns ``(cell, start, members, geometry, picks (2,
    n), gaps (n,))``: the grid, then scratch for :func:`fill_separation`.
    """
    n = measured.shape[0]
    cell, start, members, geometry = cell_grid(measured, reach, SCAN_TEAM)
    return cell, start, members, geometry, np.empty((2, n), dtype=np.int64), np.empty(n)


@njit_inline
def _candidates(i: int, measured: np.ndarray, reach: float, grid: tuple, out: np.ndarray) -> int:
    """The robots other than ``i`` within ``reach`` of it (``<=``), ascending, into ``out``; their number."""
    count = 0
    for q in range(cell_candidates(i, grid, out)):
        j = out[q]
        dx = measured[j, 0] - measured[i, 0]
        dy = measured[j, 1] - measured[i, 1]
        if dx * dx + dy * dy <= reach * reach:
            out[count] = j
            count += 1
    out[:count].sort()
    return count


@njit
def fill_separation(i: int, measured: np.ndarray, preds: np.ndarray, sep: np.ndarray, grid: tuple) -> tuple:
    """Robot ``i``'s separation rows ``(rows (T, c, 4), upper (T, c))``; ``c = 0`` when none apply.

    ``sep = [d, activation, reach]`` (m); ``grid``: :func:`neighbour_grid` of
    ``measured`` with this ``reach``.
    """
    horizon = preds.shape[1] - 1
    d, activation, reach = sep[0], sep[1], sep[2]
    near, chosen, gaps = grid[4][0], grid[4][1], grid[5]
    count = 0
    close2 = (d + activation) ** 2 * (1.0 + 1e-9)  # a squared-distance screen, looser than the test below
    for q in range(_candidates(i, measured, reach, grid, near)):
        j = near[q]
        best2 = np.inf
        for k in range(horizon):
            dx = preds[i, k + 1, 0] - preds[j, k + 1, 0]
            dy = preds[i, k + 1, 1] - preds[j, k + 1, 1]
            best2 = min(best2, dx * dx + dy * dy)
        if best2 >= close2:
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
