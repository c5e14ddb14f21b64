"""One QP, condensed and solved in compiled code: :func:`condense_qp` then DAQP's C solve.

This is what the dense backend does for one problem, as one compiled
function that the compiled controller loop (:mod:`formation_mpc.core.robot_step`)
calls too. ``solver = (sense, x, lam, problem, result, settings, work)`` holds
DAQP's buffers and its set-up workspace (:class:`formation_mpc.qp.dense.DaqpBuffers`;
:func:`~formation_mpc.core.daqp_c.solve_reusing`).
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.condense_kernels import condense_qp
from formation_mpc.core.daqp_c import solve_reusing
from formation_mpc.core.jit import njit_inline


@njit_inline
def solve_qp(dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple, solver: tuple) -> tuple[int, int, int]:
    """Condense the problem ``(dyn, terms, params)`` into ``ws`` and solve it with DAQP.

    Returns
    -------
    (int, int, int)
        DAQP's exit flag (``1`` or ``2`` optimal; ``-100`` when the solution is
        not finite), the number of variables ``n`` (the inputs are
        ``solver[1][:2T]``) and DAQP's iterations.
    """
    G = ws[0]
    H, f, A_g, upper, lower = ws[1], ws[2], ws[3], ws[4], ws[5]
    sense, x, lam, problem, result, settings, work = solver
    n, m_g, _constant = condense_qp(dyn, terms, params, ws)
    qp = (H, f, A_g, upper, lower, sense, x, lam)
    flag, iterations = solve_reusing(qp, (n, n + m_g, n), (problem, result, settings), work)
    if flag == 1 or flag == 2:
        for i in range(2 * G.shape[0]):
            if not math.isfinite(x[i]):
                return -100, n, iterations
    return flag, n, iterations
