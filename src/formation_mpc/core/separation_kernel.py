"""Separation rows in compiled code: :func:`formation_mpc.control.separation.separation_rows` for one robot.

Neighbours are the robots within ``reach`` of the robot's measured position,
found through a grid of square cells at least ``reach`` wide
(:func:`neighbour_grid`, built once per team step), so a robot looks at the
robots of its own and the eight adjacent cells rather than at the whole team
(``O(n)`` for the team instead of ``O(n^2)``). Of those, the ones whose
predictions come within ``d + activation`` at some stage get rows, at most
``MAX_NEIGHBOURS``, the closest first (ties by index), exactly as
:meth:`formation_mpc.control.team.TeamPlanner.separation` selects them from
:func:`~formation_mpc.control.separation.candidate_pairs`.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.control.separation import MAX_NEIGHBOURS
from formation_mpc.core.jit import njit

NO_BOUND = 1e30
SCAN_TEAM = 32
"""Teams up to this size skip the cells: each robot checks every other (``O(n)`` each, cheaper when small)."""


@njit
def neighbour_grid(measured: np.ndarray, reach: float) -> tuple:
    """The robots bucketed into square cells of side ``>= reach`` (m), from the states (n, 4).

    The side grows beyond ``reach`` when the team is spread so thin that the
    grid would have more than about ``4 n`` cells. A team of at most
    :data:`SCAN_TEAM` robots, or one with a position that is not finite, gets
    no cells (``nx = ny = 0``): each robot then checks all the others. Returns
    ``(cell (n,), start (cells + 1,), members (n,), geometry, picks (2, n),
    gaps (n,))``: robot ``i`` is in cell ``cell[i]``, whose robots are
    ``members[start[c]:start[c + 1]]`` in index order, ``geometry = [x0, y0,
    side, nx, ny]``; ``picks`` and ``gaps`` are scratch for :func:`fill_separation`.
    """
    n = measured.shape[0]
    scratch = np.empty((2, n), dtype=np.int64), np.empty(n)
    cells_pay = n > SCAN_TEAM
    x0, y0 = np.inf, np.inf
    x1, y1 = -np.inf, -np.inf
    for i in range(n):
        if not (math.isfinite(measured[i, 0]) and math.isfinite(measured[i, 1])):
            cells_pay = False  # a position not finite has no cell: check every robot, as in a small team
        x0, x1 = min(x0, measured[i, 0]), max(x1, measured[i, 0])
        y0, y1 = min(y0, measured[i, 1]), max(y1, measured[i, 1])
    if not cells_pay:  # no cells (nx = ny = 0): every robot looks at every other
        empty = np.zeros(0, dtype=np.int64)
        return np.zeros(n, dtype=np.int64), empty, empty, np.zeros(5), scratch[0], scratch[1]
    width, height = x1 - x0, y1 - y0
    cells = 4.0 * max(n, 1)
    side = max(reach, math.sqrt(width * height / cells), max(width, height) / cells, 1e-9)
    nx, ny = int(width / side) + 1, int(height / side) + 1
    cell = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        cx = min(int((measured[i, 0] - x0) / side), nx - 1)
        cy = min(int((measured[i, 1] - y0) / side), ny - 1)
        cell[i] = cy * nx + cx
        start[cell[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, dtype=np.int64)
    for i in range(n):  # in index order, so each cell lists its robots by index
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    geometry = np.array([x0, y0, side, float(nx), float(ny)])
    return cell, start, members, geometry, scratch[0], scratch[1]


@njit
def _candidates(i: int, measured: np.ndarray, reach: float, grid: tuple, out: np.ndarray) -> int:
    """The robots other than ``i`` within ``reach`` of it, ascending, into ``out``; their number."""
    cell, start, members, geometry = grid[0], grid[1], grid[2], grid[3]
    nx, ny = int(geometry[3]), int(geometry[4])
    if nx == 0:  # a small team: no cells, all robots in index order
        count = 0
        for j in range(measured.shape[0]):
            dx = measured[j, 0] - measured[i, 0]
            dy = measured[j, 1] - measured[i, 1]
            if j != i and dx * dx + dy * dy <= reach * reach:
                out[count] = j
                count += 1
        return count
    cx, cy = cell[i] % nx, cell[i] // nx
    count = 0
    for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
        for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
            c = gy * nx + gx
            for m in range(start[c], start[c + 1]):
                j = members[m]
                if j == i:
                    continue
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
