"""The dead-band reaches the controllers of a run, and a zero window changes nothing."""

from __future__ import annotations

import numpy as np

from formation_mpc import simulate


def test_a_vanishing_window_is_the_plain_run() -> None:
    """A window of 1e-12 m takes the dead-band path (slack rows, the readable term builder) and
    must give the plain run's states to within what such a window can move them."""
    a = simulate(strategy="dual", path="turn", duration_s=4.0)
    b = simulate(strategy="dual", path="turn", duration_s=4.0, overrides=["formation.deadband_m=1e-12"])
    np.testing.assert_allclose(a.log.states, b.log.states, rtol=0, atol=1e-6)
    assert np.max(np.abs(a.log.states[-1] - a.log.states[0])) > 1.0  # the team moved


def test_window_changes_the_run_and_bounds_nothing_else() -> None:
    plain = simulate(strategy="dual", path="turn", duration_s=8.0)
    windowed = simulate(strategy="dual", path="turn", duration_s=8.0, overrides=["formation.deadband_m=0.05"])
    assert np.max(np.abs(plain.log.states - windowed.log.states)) > 1e-3
    assert windowed.metrics["solver_failures"] == 0
    u = windowed.log.inputs
    assert np.max(np.abs(u[:, :, 0])) <= 5.0 + 1e-9
    assert np.max(np.abs(u[:, :, 1])) <= np.radians(120.0) + 1e-9

