"""Compiled steps of one re-linearization: linearize and condense in one call, then accept.

:func:`linearize_condense_into` is :func:`formation_mpc.core.model_kernels.linearize_into`
followed by :func:`formation_mpc.core.condense_kernels.condense_into`;
:func:`accept_into` checks a QP solution, measures the input change, takes the
new inputs and rolls them out (:func:`formation_mpc.core.model_kernels.rollout_into`). The
controller's readable loop (``RobotController.solve`` with ``keep_problems``)
stays the definition; ``tests/test_fast_path.py`` checks that both agree.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.condense_kernels import condense_into
from formation_mpc.core.jit import njit
from formation_mpc.core.model_kernels import linearize_into, rollout_into


@njit
def linearize_condense_into(
    x_bar: np.ndarray,
    dt: float,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    x0: np.ndarray,
    rows: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    weights_r_rd: np.ndarray,
    u_prev: np.ndarray,
    bounds: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    f: np.ndarray,
    A_g: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
) -> None:
    """Linearize around ``x_bar`` (T + 1, 4) and condense into the workspace arrays.

    ``weights_r_rd`` is ``[r, rd]`` (2, 2); ``bounds`` is ``[a_max, omega_max,
    v_min, v_max, domega_step_max]``.
    """
    linearize_into(x_bar, dt, A, C)
    condense_into(
        A, B, C, x0, rows, targets, weights, weights_r_rd[0], weights_r_rd[1], u_prev,
        bounds[0], bounds[1], bounds[2], bounds[3], bounds[4], G, H, f, A_g, upper, lower,
    )


@njit
def accept_into(
    solution: np.ndarray, u_bar: np.ndarray, x0: np.ndarray, dt: float, x_bar: np.ndarray
) -> float:
    """Take the flat QP ``solution`` as the new ``u_bar`` (T, 2) and roll it out into ``x_bar``.

    Returns the summed absolute input change, or -1 when the solution is not
    finite (then nothing is written).
    """
    n = u_bar.shape[0]
    for i in range(2 * n):
        if not math.isfinite(solution[i]):
            return -1.0
    change = 0.0
    for k in range(n):
        for j in range(2):
            value = solution[2 * k + j]
            change += abs(value - u_bar[k, j])
            u_bar[k, j] = value
    rollout_into(x0, u_bar, dt, x_bar)
    return change
