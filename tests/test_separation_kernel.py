"""The compiled separation rows: the grid finds what a k-d tree finds, the rows are the readable ones."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.separation import ACTIVATION_M, candidate_pairs, separation_rows
from formation_mpc.core.separation_kernel import (
    MAX_NEIGHBOURS,
    NO_BOUND,
    _candidates,
    fill_separation,
    neighbour_grid,
)


def _teams() -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(25) * 0.5, np.arange(40) * 0.5), -1).reshape(-1, 2)
    return [
        rng.uniform(-5, 5, (30, 2)),  # dense, small: no cells
        rng.uniform(-5, 5, (300, 2)),  # dense, in cells
        rng.uniform(-500, 500, (40, 2)),  # sparse: the cells grow beyond the reach
        np.column_stack([np.linspace(0, 1e4, 50), np.zeros(50)]),  # a long line
        grid,  # the 1000-robot grid, with distances exactly at the reach
        np.zeros((3, 2)),  # on one point
        np.zeros((1, 2)),
    ]


@pytest.mark.parametrize("team", range(7))
@pytest.mark.parametrize("reach", [0.5, 3.3, 40.0])
def test_grid_candidates_are_the_kd_tree_pairs(team: int, reach: float) -> None:
    positions = _teams()[team]
    measured = np.column_stack([positions, np.zeros((len(positions), 2))])
    grid = neighbour_grid(measured, reach)
    expected = candidate_pairs(positions, reach)
    out = np.empty(len(positions), dtype=np.int64)
    for i in range(len(positions)):
        count = _candidates(i, measured, reach, grid, out)
        np.testing.assert_array_equal(out[:count], expected[i])


@pytest.mark.parametrize("small", [True, False])
def test_rows_equal_the_readable_selection_and_rows(small: bool) -> None:
    rng = np.random.default_rng(11)
    n, horizon, d = 12 if small else 60, 5, 0.5
    measured = np.column_stack([rng.uniform(0, 2 if small else 12, (n, 2)), np.zeros((n, 2))])
    preds = np.repeat(measured[:, None, :], horizon + 1, axis=1)
    preds[:, 1:, :2] += rng.normal(scale=0.05, size=(n, horizon, 2)).cumsum(axis=1)
    reach = 3.0
    grid = neighbour_grid(measured, reach)
    near = candidate_pairs(measured[:, :2], reach)
    got_any = False
    for i in range(n):
        rows, upper = fill_separation(i, measured, preds, np.array([d, ACTIVATION_M, reach]), grid)
        gap = np.min(np.hypot(*(preds[near[i], 1:, :2] - preds[i, None, 1:, :2]).transpose(2, 0, 1)), axis=1)
        close = np.flatnonzero(gap < d + ACTIVATION_M)
        if close.size == 0:
            assert rows.shape[1] == 0
            continue
        chosen = near[i][close[np.argsort(gap[close], kind="stable")][:MAX_NEIGHBOURS]]
        want = separation_rows(preds[i, 1:, :2], preds[chosen, 1:, :2], d)
        present = want.upper < NO_BOUND  # an absent row is no row: its coefficients do not matter
        np.testing.assert_array_equal(upper < NO_BOUND, present)
        np.testing.assert_allclose(rows[present], want.rows[present], rtol=0, atol=1e-12)
        np.testing.assert_allclose(upper[present], want.upper[present], rtol=0, atol=1e-12)
        got_any = got_any or bool(present.any())
    assert got_any


def test_a_position_not_finite_falls_back_to_checking_every_robot() -> None:
    positions = np.random.default_rng(5).uniform(-20, 20, (40, 2))
    positions[7] = np.nan
    measured = np.column_stack([positions, np.zeros((40, 2))])
    grid = neighbour_grid(measured, 5.0)
    assert grid[3][3] == 0  # no cells
    out = np.empty(40, dtype=np.int64)
    finite = np.isfinite(positions[:, 0])
    for i in np.flatnonzero(finite):
        count = _candidates(i, measured, 5.0, grid, out)
        within = np.flatnonzero(finite & (np.hypot(*(positions - positions[i]).T) <= 5.0))
        np.testing.assert_array_equal(out[:count], within[within != i])
