"""The run's timing medians: the values of np.median, bit for bit."""

from __future__ import annotations

import numpy as np

from formation_mpc.sim.medians import median


def test_median_is_np_median_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 4, 7, 100, 101, 2400, 2401):
        for values in (rng.random(n) * 1e-5, rng.normal(0.0, 1.0, n), np.round(rng.random(n), 1),
                       np.full(n, 2.5e-6)):
            assert median(values).hex() == float(np.median(values)).hex()
        grid = rng.random((n, 3))
        assert median(grid).hex() == float(np.median(grid)).hex()


def test_median_of_values_with_a_nan_is_nan_as_np_median() -> None:
    values = np.array([1.0, np.nan, 3.0, 2.0])
    assert np.isnan(median(values)) and np.isnan(np.median(values))
    assert np.isnan(median(values[:3]))
