"""One robot's re-linearization loop (section IV-C) in compiled code.

The loop of :meth:`formation_mpc.control.controller.RobotController.solve` with a
compiled backend: roll out the warm start, then up to ``max_iterations`` times
linearize (:func:`~formation_mpc.core.model_kernels.linearize_into`), condense
and solve (:func:`~formation_mpc.core.qp_kernel.solve_qp`), take the new inputs
and roll them out, until the summed absolute input change is below
``du_tolerance``. The readable loop (``RobotController`` with a readable
backend) is its definition; tests check both agree at every step.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.jit import njit_borrowing, njit_inline
from formation_mpc.core.model_kernels import linearize_into, rollout_into
from formation_mpc.core.qp_kernel import solve_qp


@njit_inline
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


@njit_borrowing
def iterate(
    state: tuple, terms: tuple, plan: tuple, model: tuple, qp: tuple, loop: tuple
) -> tuple[int, int, bool]:
    """Iterate linearization and QP from the warm start in ``plan``.

    Parameters
    ----------
    state : tuple
        ``(x0 (4,), u_prev (2,))``: measured state and last applied input.
    terms : tuple
        The kernel's ``terms`` (:mod:`formation_mpc.core.condense_kernels`).
    plan : tuple
        ``(u_bar (T, 2), x_bar (T + 1, 4))``: the warm start in, the result out.
    model : tuple
        ``(A (T, 4, 4), B (T, 4, 2), C (T, 4))``: buffers, ``B`` constant.
    qp : tuple
        ``(params, ws, solver)``: the packed weights and bounds, condensing and DAQP buffers.
    loop : tuple
        ``(dt, max_iterations, du_tolerance)`` (s, count, m/s^2 + rad/s).

    Returns
    -------
    (int, int, bool)
        QPs solved, QPs failed, and whether any succeeded (else ``plan`` is
        the warm start and its rollout).
    """
    x0, u_prev = state
    u_bar, x_bar = plan
    A, B, C = model
    params, ws, solver = qp
    dt, max_iterations, du_tolerance = loop
    rollout_into(x0, u_bar, dt, x_bar)
    iterations = 0
    failures = 0
    solved = False
    for _ in range(max_iterations):
        linearize_into(x_bar, dt, A, C)
        flag, _n, _qp_iterations = solve_qp((A, B, C, x0, u_prev), terms, params, ws, solver)
        iterations += 1
        if flag != 1 and flag != 2:
            failures += 1
            break
        change = accept_into(solver[1], u_bar, x0, dt, x_bar)
        solved = True
        if change < du_tolerance:
            break
    return iterations, failures, solved
