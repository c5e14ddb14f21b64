"""One cell grid for every neighbour search: the robots bucketed into square cells, in O(n) memory.

Two searches run on it: the team step's separation rows (robots within
``reach`` of a robot, :mod:`formation_mpc.core.separation_kernel`) and the
safety filter's pairs (pairs closer than ``reach_i + reach_j``,
:func:`formation_mpc.sim.neighbours.near_pairs`). Each builds a grid with
:func:`cell_grid` for its cutoff and asks :func:`cell_candidates` for the
robots that can lie within it of a robot, then applies its own exact
distance test: the grid only rules robots out, never in, so a search
returns exactly what testing every robot would.

Why no robot within the cutoff is missed: the cells are at least the cutoff
wide (widened by a relative ``1e-9`` past the rounding of the cell index), so
two points closer than that lie in the same or adjacent cells, and a robot's
candidates are the robots of the 3 x 3 cells around its own. The side grows
beyond the cutoff when the team is spread so thin that the grid would have
more than about ``4 n`` cells, which keeps the memory O(n) whatever the
spread. A small team, or one with a position that is not finite, gets no
cells: every robot is a candidate of every other.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.jit import njit, njit_inline

SIDE_PAD = 1e-9
"""Relative widening of a cell past the cutoff: two points the cutoff apart never land two cells apart."""


@njit_inline
def start_capacity(n: int) -> int:
    """Entries of :func:`cell_grid_into`'s ``start`` and ``fill`` for ``n`` points: enough for every grid
    :func:`cell_grid_into` builds (at most ``3 * 4 n + 1`` cells; see there), with room for rounding."""
    return 12 * max(n, 1) + 8


@njit
def grid_buffers(n: int) -> tuple:
    """Buffers of :func:`cell_grid_into` for ``n`` points: ``(cell (n,), start, members (n,), geometry (5,),
    fill)``, ``start`` and ``fill`` of :func:`start_capacity` entries."""
    size = start_capacity(n)
    return (np.empty(n, dtype=np.int64), np.empty(size, dtype=np.int64), np.empty(n, dtype=np.int64),
            np.empty(5), np.empty(size, dtype=np.int64))


@njit_inline
def cell_grid_into(points: np.ndarray, cutoff: float, small: int, buffers: tuple) -> tuple:
    """:func:`cell_grid` into ``buffers`` (:func:`grid_buffers` of ``len(points)``); the grid, views of them.

    The grid has at most ``nx ny <= (w / side + 1)(h / side + 1) <= 4 n + 2 * 4 n + 1`` cells
    (``side >= sqrt(w h / 4n)`` and ``side >= max(w, h) / 4n``); a grid that would not fit
    ``start`` all the same gets no cells, which only makes every robot a candidate.
    """
    cell, start, members, geometry, fill = buffers
    n = points.shape[0]
    cells_pay = n > small
    x0, y0 = np.inf, np.inf
    x1, y1 = -np.inf, -np.inf
    for i in range(n):
        if not (math.isfinite(points[i, 0]) and math.isfinite(points[i, 1])):
            cells_pay = False  # a position not finite has no cell: every robot is a candidate
        x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
        y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    nx = ny = 0
    side = 0.0
    if cells_pay:
        width, height = x1 - x0, y1 - y0
        cells = 4.0 * max(n, 1)
        side = max(cutoff * (1.0 + SIDE_PAD), math.sqrt(width * height / cells), max(width, height) / cells,
                   1e-9)
        nx, ny = int(width / side) + 1, int(height / side) + 1
        if nx * ny + 1 > start.shape[0]:
            nx = ny = 0
    geometry[0], geometry[1], geometry[2], geometry[3], geometry[4] = x0, y0, side, float(nx), float(ny)
    if nx == 0:
        cell[:] = 0
        return cell, start[:0], members[:0], geometry
    start[: nx * ny + 1] = 0
    for i in range(n):
        cx = min(int((points[i, 0] - x0) / side), nx - 1)
        cy = min(int((points[i, 1] - y0) / side), ny - 1)
        cell[i] = cy * nx + cx
        start[cell[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
        fill[c] = start[c]
    for i in range(n):  # in index order, so each cell lists its robots by index
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return cell, start[: nx * ny + 1], members, geometry


@njit
def cell_grid(points: np.ndarray, cutoff: float, small: int) -> tuple:
    """The robots of ``points`` (n, >= 2; columns x, y in m) in square cells of side ``>= cutoff`` (m).

    Parameters
    ----------
    points : ndarray, shape (n, k), k >= 2
        Positions in the first two columns (m).
    cutoff : float
        The largest distance a search asks about (m, >= 0).
    small : int
        Teams of at most this many robots get no cells.

    Returns
    -------
    tuple
        ``(cell (n,), start (cells + 1,), members (n,), geometry)``: robot
        ``i`` is in cell ``cell[i]``, whose robots are
        ``members[start[c]:start[c + 1]]`` in index order; ``geometry = [x0,
        y0, side, nx, ny]``, ``nx = ny = 0`` when there are no cells. Fresh
        arrays (:func:`cell_grid_into` on new :func:`grid_buffers`).
    """
    return cell_grid_into(points, cutoff, small, grid_buffers(points.shape[0]))


@njit_inline
def cell_candidates(i: int, grid: tuple, out: np.ndarray) -> int:
    """The robots other than ``i`` that can be within the grid's cutoff of it, into ``out``; their number.

    Every other robot in index order when the grid has no cells, else the
    robots of the 3 x 3 cells around robot ``i``'s, cell by cell (each in
    index order). ``grid`` is :func:`cell_grid`'s (its first four entries);
    ``out`` holds at least ``n - 1`` entries.
    """
    cell, start, members, geometry = grid[0], grid[1], grid[2], grid[3]
    nx, ny = int(geometry[3]), int(geometry[4])
    count = 0
    if nx == 0:
        for j in range(cell.shape[0]):
            if j != i:
                out[count] = j
                count += 1
        return count
    cx, cy = cell[i] % nx, cell[i] // nx
    for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
        for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
            c = gy * nx + gx
            for m in range(start[c], start[c + 1]):
                if members[m] != i:
                    out[count] = members[m]
                    count += 1
    return count


@njit_inline
def insertion_sort(keys: np.ndarray, count: int) -> None:
    """Sort ``keys[:count]`` ascending in place (a robot's few candidates: no call, no allocation)."""
    for a in range(1, count):
        key = keys[a]
        b = a - 1
        while b >= 0 and keys[b] > key:
            keys[b + 1] = keys[b]
            b -= 1
        keys[b + 1] = key
