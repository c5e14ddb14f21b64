"""The dead-band reaches the controllers of a run, and a zero window changes nothing."""

from __future__ import annotations

import numpy as np

from formation_mpc import simulate
from formation_mpc.sim.metrics import control_effort


def test_zero_window_is_the_plain_run() -> None:
    a = simulate(strategy="dual", path="turn", duration_s=4.0)
    b = simulate(strategy="dual", path="turn", duration_s=4.0, overrides=["formation.deadband_m=0.0"])
    np.testing.assert_array_equal(a.log.states, b.log.states)


def test_window_changes_the_run_and_bounds_nothing_else() -> None:
    plain = simulate(strategy="dual", path="turn", duration_s=8.0)
    windowed = simulate(strategy="dual", path="turn", duration_s=8.0, overrides=["formation.deadband_m=0.05"])
    assert np.max(np.abs(plain.log.states - windowed.log.states)) > 1e-3
    assert windowed.metrics["solver_failures"] == 0
    u = windowed.log.inputs
    assert np.max(np.abs(u[:, :, 0])) <= 5.0 + 1e-9
    assert np.max(np.abs(u[:, :, 1])) <= np.radians(120.0) + 1e-9


def test_control_effort_is_the_summed_input_change() -> None:
    inputs = np.zeros((4, 2, 2))
    inputs[1, 0] = (1.0, -0.5)
    inputs[2, 0] = (1.0, 0.5)
    inputs[3, 1] = (0.0, 2.0)
    # robot 0: |1| + |-0.5|, then |0| + |1|, then |-1| + |-0.5|; robot 1: |2|
    assert control_effort(inputs) == 1.5 + 1.0 + 1.5 + 2.0
