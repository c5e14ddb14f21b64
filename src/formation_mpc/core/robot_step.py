"""One robot's re-linearization loop (section IV-C) in compiled code.

The loop of :meth:`formation_mpc.control.controller.RobotController.solve` with a
compiled backend: roll out the warm start and linearize around it, then up to
``max_iterations`` times condense and solve (:func:`~formation_mpc.core.qp_kernel.solve_qp`),
take the new inputs, roll them out and linearize around them (each rollout and its
linearization in one pass, :func:`~formation_mpc.core.model_kernels.rollout_linearize_into`),
until the summed absolute input change is below ``du_tolerance``. The readable loop
(``RobotController`` with a readable backend) is its definition; tests check both agree at
every step.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.jit import njit_borrowing, njit_inline
from formation_mpc.core.model_kernels import rollout_linearize_into
from formation_mpc.core.qp_kernel import solve_qp


@njit_inline
def accept_into(solution: np.ndarray, plan: tuple, x0: np.ndarray, dt: float, model: tuple) -> float:
    """Take the flat QP ``solution`` as the new ``u_bar`` of ``plan = (u_bar (T, 2), x_bar (T + 1, 4))``,
    roll it out into ``x_bar`` and linearize around that into ``model = (A, B, C)``
    (:func:`~formation_mpc.core.model_kernels.rollout_linearize_into`).

    Returns the summed absolute input change, or -1 when the solution is not
    finite (then nothing is written).
    """
    u_bar, x_bar = plan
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
    rollout_linearize_into(x0, u_bar, dt, x_bar, model[0], model[2])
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
        ``(A (T, 4, 4), B (T, 4, 2), C (T, 4))``: buffers, ``B`` constant (``A`` and ``C`` are left
        linearized around the final rollout).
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
    rollout_linearize_into(x0, u_bar, dt, x_bar, A, C)  # each rollout comes with its linearization
    iterations = 0
    failures = 0
    solved = False
    for _ in range(max_iterations):
        flag, _n, _qp_iterations = solve_qp((A, B, C, x0, u_prev), terms, params, ws, solver)
        iterations += 1
        if flag != 1 and flag != 2:
            failures += 1
            break
        change = accept_into(solver[1], plan, x0, dt, model)
        solved = True
        if change < du_tolerance:
            break
    return iterations, failures, solved
