"""The QP data of qp/problem.py: stacked cost terms and the cost they define."""

from __future__ import annotations

import numpy as np

from formation_mpc.qp.problem import StateTerms


def part(m: int, value: float, deadband: float | None) -> StateTerms:
    rows = np.zeros((2, m, 4))
    rows[:, :, 0] = 1.0
    band = None if deadband is None else np.full((2, m), deadband)
    return StateTerms(rows=rows, targets=np.full((2, m), value), weights=np.ones((2, m)), deadband=band)


def test_stack_concatenates_rows_targets_weights_and_dead_bands() -> None:
    stacked = StateTerms.stack([part(1, 1.0, None), part(2, 2.0, 0.3), part(1, 3.0, None)])
    assert stacked.rows.shape == (2, 4, 4)
    np.testing.assert_array_equal(stacked.targets, [[1, 2, 2, 3]] * 2)
    np.testing.assert_array_equal(stacked.deadband, [[0.0, 0.3, 0.3, 0.0]] * 2)
    assert stacked.has_deadband()
    plain = StateTerms.stack([part(1, 1.0, None), part(2, 2.0, None)])
    assert plain.deadband is None and not plain.has_deadband()


def test_excess_is_the_residual_beyond_the_window() -> None:
    t = part(3, 0.0, 0.5)
    np.testing.assert_allclose(t.excess(np.array([[0.2, -0.7, 1.5]] * 2)), [[0.0, -0.2, 1.0]] * 2)
    r = np.array([[0.2, -0.7, 1.5]] * 2)
    assert part(3, 0.0, None).excess(r) is r
