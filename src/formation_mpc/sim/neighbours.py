"""Which robots are near one another: pairs closer than the sum of their reaches, in O(n) memory.

:func:`near_pairs` lists every pair ``(i, j)``, ``i < j``, whose points are
closer than ``reach_i + reach_j``, in lexicographic order (the order of the
all-pairs list ``(0, 1), (0, 2), ..., (n - 2, n - 1)`` with the far pairs left
out). Small teams are scanned pair by pair; larger ones through the cell grid
of :mod:`formation_mpc.core.neighbour_grid` (the one the team step's
separation search uses) with cells at least ``2 max(reach)`` wide: two
points closer than that lie in the same or adjacent cells, so only the 3 x 3
cells around each robot are searched, and memory is O(n + pairs) however far
apart robots are.

Used by the safety filter (sim/safety_filter.py) with each robot's braking
reach; any per-step all-pairs check (the team monitor's contact test, say)
could use it with the bodies' radii plus what it looks for.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit
from formation_mpc.core.neighbour_grid import cell_candidates, cell_grid, insertion_sort

SCAN_ALL_BELOW = 48  # robots: below this, every pair is tested directly


@njit
def all_pairs(n: int) -> np.ndarray:
    """Every pair ``(i, j)``, ``i < j``, of ``n`` robots (n (n - 1) / 2, 2), lexicographic."""
    out = np.empty((n * (n - 1) // 2, 2), dtype=np.int64)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            out[p, 0] = i
            out[p, 1] = j
            p += 1
    return out


@njit
def _is_near(points: np.ndarray, reach: np.ndarray, i: int, j: int) -> bool:
    dx, dy, r = points[i, 0] - points[j, 0], points[i, 1] - points[j, 1], reach[i] + reach[j]
    return dx * dx + dy * dy < r * r


@njit
def _scan_all(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    pairs = all_pairs(points.shape[0])
    keep = np.zeros(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        keep[p] = _is_near(points, reach, pairs[p, 0], pairs[p, 1])
    return pairs[keep]


@njit
def _scan_cells(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """:func:`near_pairs` through the cell grid of :mod:`formation_mpc.core.neighbour_grid`."""
    n = points.shape[0]
    grid = cell_grid(points, 2.0 * np.max(reach), 0)  # reach_i + reach_j <= 2 max(reach)
    found = np.empty((8 * n, 2), dtype=np.int64)
    count = 0
    near = np.empty(n, dtype=np.int64)
    mine = np.empty(n, dtype=np.int64)  # robot i's neighbours j > i, sorted before they are appended
    for i in range(n):
        size = 0
        for q in range(cell_candidates(i, grid, near)):
            j = near[q]
            if j > i and _is_near(points, reach, i, j):
                mine[size] = j
                size += 1
        insertion_sort(mine, size)
        if count + size > found.shape[0]:
            grown = np.empty((2 * (count + size), 2), dtype=np.int64)
            grown[:count] = found[:count]
            found = grown
        for k in range(size):
            found[count, 0] = i
            found[count, 1] = mine[k]
            count += 1
    return found[:count]


@njit
def near_pairs(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, with ``||p_i - p_j|| < reach_i + reach_j`` (P, 2), lexicographic.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Positions (m).
    reach : ndarray, shape (n,)
        Each point's reach (m, >= 0).

    A team with a non-finite position gets every pair (nothing can be ruled out).
    """
    n = points.shape[0]
    if n < SCAN_ALL_BELOW:
        return _scan_all(points, reach)
    for i in range(n):
        if not (np.isfinite(points[i, 0]) and np.isfinite(points[i, 1]) and np.isfinite(reach[i])):
            return all_pairs(n)
    return _scan_cells(points, reach)


@njit
def clusters(members: np.ndarray, n: int) -> np.ndarray:
    """Connected groups of robots linked by rows: the group label of each robot (n,), -1 in none.

    ``members`` (R, 2) lists each row's robots, ``-1`` for a row of one robot.
    Labels count from 0 in the order of each group's smallest robot.
    """
    parent = np.full(n, -1, dtype=np.int64)
    for r in range(members.shape[0]):
        for c in range(2):
            i = members[r, c]
            if i >= 0 and parent[i] < 0:
                parent[i] = i
        a, b = members[r, 0], members[r, 1]
        if a >= 0 and b >= 0:
            ra, rb = _root(parent, a), _root(parent, b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    label = np.full(n, -1, dtype=np.int64)
    groups = 0
    for i in range(n):
        if parent[i] >= 0:
            root = _root(parent, i)
            if root == i:
                label[i] = groups
                groups += 1
            else:
                label[i] = label[root]
    return label


@njit
def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i
