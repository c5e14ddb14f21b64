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
from formation_mpc.core.neighbour_grid import cell_candidates, cell_grid_into, grid_buffers, insertion_sort

NO_BOUND = 1e30
SCAN_TEAM = 32
"""Teams up to this size skip the cells: each robot checks every other (``O(n)`` each, cheaper when small)."""

MAX_NEIGHBOURS = 8
"""At most this many neighbours get rows, the closest (smallest predicted gap) first."""


@njit
def neighbour_buffers(n: int) -> tuple:
    """Buffers of :func:`neighbour_grid_into` for a team of ``n`` robots: the grid's
    (:func:`~formation_mpc.core.neighbour_grid.grid_buffers`), then ``picks (2, n)`` and ``gaps (n,)``."""
    return grid_buffers(n), np.empty((2, n), dtype=np.int64), np.empty(n)


@njit_inline
def neighbour_grid_into(measured: np.ndarray, reach: float, buffers: tuple) -> tuple:
    """The robots of ``measured`` (n, 4) in the cells of :func:`~formation_mpc.core.neighbour_grid.cell_grid`,
    built in ``buffers`` (:func:`neighbour_buffers`).

    Cells at least ``reach`` (m) wide; a team of at most :data:`SCAN_TEAM`
    robots gets none. Returns ``(cell, start, members, geometry, picks (2,
    n), gaps (n,))``: the grid, then scratch for :func:`fill_separation`.
    """
    cell, start, members, geometry = cell_grid_into(measured, reach, SCAN_TEAM, buffers[0])
    return cell, start, members, geometry, buffers[1], buffers[2]


@njit
def neighbour_grid(measured: np.ndarray, reach: float) -> tuple:
    """:func:`neighbour_grid_into` on fresh buffers."""
    return neighbour_grid_into(measured, reach, neighbour_buffers(measured.shape[0]))


@njit_inline
def _closest_first(gaps: np.ndarray, chosen: np.ndarray, count: int) -> None:
    """Reorder ``gaps[:count]`` ascending and ``chosen`` with it, ties kept in their order (a stable sort)."""
    for a in range(1, count):
        gap, j = gaps[a], chosen[a]
        b = a - 1
        while b >= 0 and gaps[b] > gap:
            gaps[b + 1] = gaps[b]
            chosen[b + 1] = chosen[b]
            b -= 1
        gaps[b + 1] = gap
        chosen[b + 1] = j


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
    insertion_sort(out, count)
    return count


@njit_inline
def _neighbours(i: int, measured: np.ndarray, preds: np.ndarray, sep: np.ndarray, grid: tuple) -> int:
    """Robot ``i``'s neighbours with rows, closest first (ties by index), into ``grid[4][1]``; their number.

    The robots within ``reach`` whose predictions come within ``d + activation``
    (m) of robot ``i``'s at some stage, at most :data:`MAX_NEIGHBOURS`.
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
    _closest_first(gaps, chosen, count)
    return min(count, MAX_NEIGHBOURS)


@njit_inline
def separation_rows_into(i: int, measured: np.ndarray, preds: np.ndarray, sep: np.ndarray, grid: tuple,
                         buffers: tuple) -> tuple:
    """:func:`fill_separation` into ``buffers = (rows (>= T * MAX_NEIGHBOURS * 4,), upper (>= T *
    MAX_NEIGHBOURS,))``: the rows ``(T, c, 4)`` and bounds ``(T, c)`` are views of their leading parts."""
    horizon = preds.shape[1] - 1
    d, activation = sep[0], sep[1]
    c = _neighbours(i, measured, preds, sep, grid)
    chosen = grid[4][1]
    rows = buffers[0][: horizon * c * 4].reshape((horizon, c, 4))
    upper = buffers[1][: horizon * c].reshape((horizon, c))
    rows[:] = 0.0
    upper[:] = NO_BOUND
    for col in range(c):
        j = chosen[col]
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


@njit
def fill_separation(i: int, measured: np.ndarray, preds: np.ndarray, sep: np.ndarray, grid: tuple) -> tuple:
    """Robot ``i``'s separation rows ``(rows (T, c, 4), upper (T, c))``; ``c = 0`` when none apply.

    ``sep = [d, activation, reach]`` (m); ``grid``: :func:`neighbour_grid` of
    ``measured`` with this ``reach``. Fresh arrays (the team step writes them
    into its own buffers, :func:`separation_rows_into`).
    """
    horizon = preds.shape[1] - 1
    buffers = (np.empty(horizon * MAX_NEIGHBOURS * 4), np.empty(horizon * MAX_NEIGHBOURS))
    return separation_rows_into(i, measured, preds, sep, grid, buffers)
