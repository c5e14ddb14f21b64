"""The stopped-robot fault (``[faults] stop_robot``) in compiled code, for the plant and the compiled loop.

From ``faults.stop_time_s`` on, robot ``r``'s applied inputs are overridden:
it brakes at ``faults.stop_decel`` with its yaw rate returning to 0 by
``limits.domega_max dt`` a step (the backup policy's inputs,
:func:`~formation_mpc.sim.safety_filter.braking_inputs`), or, with
``stop_decel = 0`` or once it has come to rest, its speed is set to 0 at
once. After the plant's step a robot at rest (``|v| < 1e-12``) is held where
it stopped. :meth:`SafetyLayer.stop_fault` and :meth:`SafetyLayer.after_step`
call these kernels step by step, :func:`~formation_mpc.sim.run_kernel.run_steps`
in its loop.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit_borrowing
from formation_mpc.sim.safety_filter import braking_accel, toward_zero


@njit_borrowing
def stop_fault_inputs(r: int, state: np.ndarray, applied: np.ndarray, u_prev: np.ndarray,
                      stopped: np.ndarray, fault: tuple) -> None:
    """Override robot ``r``'s row of ``applied`` (n, 2) in place (and zero its speed in ``state`` (n, 4)
    when it stops at once or has stopped).

    ``u_prev`` (n, 2) are the inputs taken the step before, ``stopped`` (n,) which robots have
    come to rest, ``fault = (stop_decel, domega_step, dt)`` (m/s^2, rad/s, s).
    """
    stop_decel, domega_step, dt = fault
    if stop_decel == 0.0 or stopped[r]:
        state[r, 3] = 0.0
        applied[r, 0] = 0.0
        applied[r, 1] = 0.0
    else:
        applied[r, 0] = braking_accel(state[r, 3], stop_decel, dt)
        applied[r, 1] = toward_zero(u_prev[r, 1], domega_step)


@njit_borrowing
def hold_stopped(r: int, before: np.ndarray, state: np.ndarray, stopped: np.ndarray) -> None:
    """After the plant's step: robot ``r`` at rest (or stopped before) stays where it was, speed 0.

    ``before`` (4,) is its state before the step, ``state`` (n, 4) the team's after it, ``stopped``
    (n,) which robots have come to rest (updated).
    """
    if stopped[r] or abs(state[r, 3]) < 1e-12:
        if stopped[r]:
            for c in range(4):
                state[r, c] = before[c]
        state[r, 3] = 0.0
        stopped[r] = True
