"""The one cell grid of both neighbour searches: each finds exactly what testing every robot finds."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.core.neighbour_grid import cell_candidates, cell_grid
from formation_mpc.core.separation_kernel import _candidates, neighbour_grid
from formation_mpc.sim.neighbours import near_pairs


def _teams() -> list[np.ndarray]:
    rng = np.random.default_rng(20261215)
    grid = np.stack(np.meshgrid(np.arange(25) * 0.5, np.arange(40) * 0.5), -1).reshape(-1, 2)
    return [
        rng.uniform(-3, 3, (20, 2)),  # small: no cells in the separation search
        rng.uniform(-5, 5, (60, 2)),
        rng.uniform(-20, 20, (400, 2)),
        rng.uniform(-1e4, 1e4, (80, 2)),  # sparse: cells wider than the cutoff
        np.column_stack([np.linspace(0, 1e3, 90), np.zeros(90)]),  # a line
        grid,  # distances exactly 0.5, 1.0, ... apart
        np.repeat(rng.uniform(0, 1, (1, 2)), 50, axis=0),  # every robot on one point
    ]


def _brute_within(points: np.ndarray, i: int, reach: float) -> np.ndarray:
    dx, dy = points[:, 0] - points[i, 0], points[:, 1] - points[i, 1]
    hit = dx * dx + dy * dy <= reach * reach
    hit[i] = False
    return np.flatnonzero(hit)


def _brute_pairs(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    i, j = np.triu_indices(points.shape[0], 1)
    dx, dy, r = points[i, 0] - points[j, 0], points[i, 1] - points[j, 1], reach[i] + reach[j]
    keep = dx * dx + dy * dy < r * r
    return np.column_stack([i[keep], j[keep]]).astype(np.int64)


@pytest.mark.parametrize("team", range(7))
@pytest.mark.parametrize("reach", [0.5, 1.0 + 1e-12, 2.7, 300.0])
def test_separation_candidates_are_every_robot_within_reach(team: int, reach: float) -> None:
    points = _teams()[team]
    measured = np.column_stack([points, np.zeros((len(points), 2))])
    grid = neighbour_grid(measured, reach)
    out = np.empty(len(points), dtype=np.int64)
    for i in range(len(points)):
        count = _candidates(i, measured, reach, grid, out)
        np.testing.assert_array_equal(out[:count], _brute_within(points, i, reach))


@pytest.mark.parametrize("team", range(7))
@pytest.mark.parametrize("scale", [0.1, 0.25, 0.5 + 1e-12, 7.0])
def test_near_pairs_are_every_pair_closer_than_their_reaches(team: int, scale: float) -> None:
    points = _teams()[team]
    reach = scale * np.random.default_rng(team).uniform(0.5, 1.0, len(points))
    np.testing.assert_array_equal(near_pairs(points, reach), _brute_pairs(points, reach))
    even = np.full(len(points), scale)  # equal reaches: the grid's pairs at exactly 2 scale apart
    np.testing.assert_array_equal(near_pairs(points, even), _brute_pairs(points, even))


@pytest.mark.parametrize("side", [0.5, 1.0, 0.3, 1.7])
def test_pairs_just_inside_and_just_outside_the_cutoffs_on_cell_edges(side: float) -> None:
    # robots on the cell edges of a grid at the cutoff, each with partners one cutoff (times 1 -+ 1e-12,
    # or exactly) away along x, y and the diagonal: <= keeps the exact ones, < drops them
    base = np.stack(np.meshgrid(np.arange(8) * side, np.arange(8) * side), -1).reshape(-1, 2)
    moves = [np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.6, 0.8])]
    points = [base]
    for f in (1.0 - 1e-12, 1.0, 1.0 + 1e-12):
        for m in moves:
            points.append(base[::7] + f * side * m)
    points = np.vstack(points)
    measured = np.column_stack([points, np.zeros((len(points), 2))])
    grid = neighbour_grid(measured, side)
    out = np.empty(len(points), dtype=np.int64)
    inside_seen = False
    for i in range(len(points)):
        count = _candidates(i, measured, side, grid, out)
        want = _brute_within(points, i, side)
        np.testing.assert_array_equal(out[:count], want)
        inside_seen = inside_seen or count > 0
    assert inside_seen
    half = np.full(len(points), 0.5 * side)
    np.testing.assert_array_equal(near_pairs(points, half), _brute_pairs(points, half))


def test_the_grid_lists_every_robot_once_and_ranks_candidates_by_cell() -> None:
    points = np.random.default_rng(9).uniform(-50, 50, (500, 2))
    cell, start, members, geometry = cell_grid(points, 2.0, 0)
    assert geometry[2] >= 2.0 and geometry[3] * geometry[4] <= 13 * 500  # O(n) cells
    assert np.array_equal(np.sort(members), np.arange(500))
    for c in range(start.size - 1):
        assert np.all(cell[members[start[c]:start[c + 1]]] == c)
    out = np.empty(500, dtype=np.int64)
    count = cell_candidates(3, (cell, start, members, geometry), out)
    assert 3 not in out[:count] and len(set(out[:count].tolist())) == count
    small = cell_grid(points[:10], 2.0, 32)
    assert small[3][3] == 0 and cell_candidates(4, small, out) == 9


@pytest.mark.parametrize("team", range(len(_teams())))
@pytest.mark.parametrize("cutoff", [0.0, 0.3, 2.0, 50.0])
def test_every_grid_fits_the_buffers_sized_before_the_points_are_known(team: int, cutoff: float) -> None:
    # the team step builds its grid into buffers of start_capacity(n) entries, allocated once per run;
    # a grid that did not fit would lose its cells (correct, slower): each of these teams keeps them
    from formation_mpc.core.neighbour_grid import cell_grid_into, grid_buffers, start_capacity

    points = _teams()[team]
    n = points.shape[0]
    fresh = cell_grid(points, cutoff, 0)
    nx, ny = int(fresh[3][3]), int(fresh[3][4])
    assert nx * ny > 0 and nx * ny + 1 <= start_capacity(n)
    reused = grid_buffers(n)
    reused[1][:] = -7
    cell_grid_into(points[::-1] * 1.5, cutoff, 0, reused)  # what an earlier step left in the buffers
    built = cell_grid_into(points, cutoff, 0, reused)
    for a, b in zip(fresh, built, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("n", [1, 2, 7, 33, 500])
def test_the_grid_buffers_hold_the_worst_spread(n: int) -> None:
    # the cell count's bound 3 (4 n) + 1: a side of max(w, h) / 4n along the long axis, sqrt(w h / 4n)
    # across, over spreads from a line to a square, at the rounding edge of every cell index
    from formation_mpc.core.neighbour_grid import start_capacity

    rng = np.random.default_rng(n)
    worst = 0
    for aspect in np.geomspace(1e-6, 1.0, 40):
        points = rng.uniform(0.0, 1.0, (n, 2)) * np.array([1e3, 1e3 * aspect])
        points[0], points[-1] = (0.0, 0.0), (1e3, 1e3 * aspect)
        grid = cell_grid(points, 0.0, 0)
        worst = max(worst, int(grid[3][3]) * int(grid[3][4]))
    assert 0 < worst and worst + 1 <= start_capacity(n)
