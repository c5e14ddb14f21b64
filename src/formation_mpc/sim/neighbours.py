"""Which robots are near one another: pairs closer than the sum of their reaches, in O(n) memory.

:func:`near_pairs` lists every pair ``(i, j)``, ``i < j``, whose points are
closer than ``reach_i + reach_j``, in lexicographic order (the order of the
all-pairs list ``(0, 1), (0, 2), ..., (n - 2, n - 1)`` with the far pairs left
out). Small teams are scanned pair by pair; larger ones through a uniform grid
of cells of side ``2 max(reach)``: two points closer than that lie in the same
or adjacent cells, so only the 3 x 3 cells around each robot are searched.
The cells are found by sorting the robots on their cell's key, never by
allocating the grid, so memory is O(n + pairs) however far apart robots are.

Used by the safety filter (sim/safety_filter.py) with each robot's braking
reach; any per-step all-pairs check (the team monitor's contact test, say)
could use it with the bodies' radii plus what it looks for.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit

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
def _cell_keys(points: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Cell column and row of each point, and the key stride ``width`` (rows plus a border of one)."""
    n = points.shape[0]
    x0, y0 = np.min(points[:, 0]), np.min(points[:, 1])
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx[i] = int(np.floor((points[i, 0] - x0) / cell))
        cy[i] = int(np.floor((points[i, 1] - y0) / cell))
    return cx, cy, int(np.max(cy)) + 3


@njit
def _cell_starts(keys: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Robots ordered by cell key (counting sort) and where each key's robots start (cells + 1,)."""
    starts = np.zeros(cells + 1, dtype=np.int64)
    for k in keys:
        starts[k + 1] += 1
    for c in range(cells):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(keys.shape[0], dtype=np.int64)
    for i in range(keys.shape[0]):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return order, starts


@njit
def _scan_cells(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    n = points.shape[0]
    cell = 2.0 * np.max(reach)
    cx, cy, width = _cell_keys(points, cell if cell > 0.0 else 1.0)
    keys = cx * width + cy + 1  # row cy + dy + 1 stays in [0, width): neighbouring keys never alias
    cells = (int(np.max(cx)) + 1) * width
    if cells > 4 * n:  # a sparse spread: sort the keys, find each cell's run by binary search
        order = np.argsort(keys)
        starts = np.empty(0, dtype=np.int64)
        sorted_keys = keys[order]
    else:
        order, starts = _cell_starts(keys, cells)
        sorted_keys = keys[order]
    found = np.empty((8 * n, 2), dtype=np.int64)
    count = 0
    mine = np.empty(n, dtype=np.int64)  # robot i's neighbours j > i, sorted before they are appended
    for i in range(n):
        size = 0
        for dx in range(-1, 2):
            # the keys of the cells (cx + dx, cy - 1 .. cy + 1) are consecutive
            first = (cx[i] + dx) * width + cy[i]
            if first < 0:
                continue
            if starts.shape[0] > 0:
                begin = starts[first] if first < cells else n
            else:
                begin = _first_at_least(sorted_keys, first)
            for k in range(begin, n):
                if sorted_keys[k] > first + 2:
                    break
                j = order[k]
                if j > i and _is_near(points, reach, i, j):
                    mine[size] = j
                    size += 1
        _insertion_sort(mine, size)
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
def _insertion_sort(a: np.ndarray, size: int) -> None:
    """Sort ``a[:size]`` in place (a robot's few neighbours)."""
    for k in range(1, size):
        value = a[k]
        m = k - 1
        while m >= 0 and a[m] > value:
            a[m + 1] = a[m]
            m -= 1
        a[m + 1] = value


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
def _first_at_least(sorted_keys: np.ndarray, key: int) -> int:
    """The first index whose key is >= ``key`` (binary search; ``len`` when none)."""
    lo, hi = 0, sorted_keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i
