"""The whole team's control step in one compiled call.

For every robot in the strategy's solve order (leaders first): its reference
and cost rows (:func:`~formation_mpc.core.terms_kernel.fill_robot_terms`), its
separation rows (:func:`~formation_mpc.core.separation_kernel.fill_separation`),
the re-linearization loop with DAQP's C solver
(:func:`~formation_mpc.core.robot_step.iterate`), the fallback plan when no QP
succeeded, and its new prediction shared with the robots solved after it. The
readable definition is :meth:`formation_mpc.control.team.TeamPlanner.plan` over
:class:`~formation_mpc.control.controller.RobotController` (tests check both
agree at every step).

Arguments (packed by :class:`formation_mpc.control.team_core.TeamCore`):

* ``static``: ``(tracks (5, L), track_ptr (n + 1,), center_yaw, center_kappa,
  terms_settings, qp_params (n, 11), loop, order (n,), links, separation)``,
  with ``links = (unlock_leader, unlock_gap, boost_leader, boost_offset, last_index)``
  and ``separation = [on, d, activation, reach]``;
* ``couplings``: ``(ptr (n + 1,), other (K,), rel (K, 2), weights (K, 3))``;
* ``team``: ``(measured (n, 4), u_prev (n, 2), nearest (n,), fallbacks_in_row (n,), has_plan (n,))``;
* ``shared``: ``(predictions (n, T + 1, 4), indices (n, T), plans (n, T, 2))``;
* ``out``: ``(inputs (n, 2), references (n, 4), predictions (n, T + 1, 4),
  iterations (n,), failures (n,), fallback (n,))`` with fallback 0 none, 1
  shifted, 2 brake;
* ``qp``: ``(B (T, 4, 2), ws, solver)``.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.layout import term_rows
from formation_mpc.core.jit import njit
from formation_mpc.core.model_kernels import rollout_into
from formation_mpc.core.robot_step import iterate
from formation_mpc.core.separation_kernel import fill_separation, neighbour_grid
from formation_mpc.core.terms_kernel import fill_robot_terms

OWN = term_rows(0)


@njit
def fallback_plan(u: np.ndarray, u_prev: np.ndarray, x0: np.ndarray, params: np.ndarray, brake: bool) -> None:
    """Overwrite ``u`` (T, 2) with the clipped shifted plan, or with a braking plan when ``brake``.

    The same plans as ``RobotController._clip`` and :func:`~formation_mpc.control.controller.braking_plan`.
    """
    a_max, omega_max, dw = params[4], params[5], params[8]
    dt_v = params[11]  # dt
    omega = u_prev[1]
    v = x0[3]
    for k in range(u.shape[0]):
        if brake:
            a = min(max(-v / dt_v, -a_max), a_max)
            omega = min(max(0.0, omega - dw), omega + dw)
            u[k, 0] = a
            u[k, 1] = omega
            v += a * dt_v
        else:
            u[k, 0] = min(max(u[k, 0], -a_max), a_max)
            omega = min(max(u[k, 1], omega - dw), omega + dw)
            omega = min(max(omega, -omega_max), omega_max)
            u[k, 1] = omega


@njit
def shift_shared(preds: np.ndarray, plans: np.ndarray, dt: float) -> None:
    """Move every prediction (n, T + 1, 4) on by one step, its last state advanced by its plan's last input.

    :meth:`formation_mpc.control.team.TeamPlanner.shift_shared` with
    :func:`formation_mpc.world.model.step`, in place.
    """
    horizon = plans.shape[1]
    for i in range(preds.shape[0]):
        px, py = preds[i, horizon, 0], preds[i, horizon, 1]
        theta, v = preds[i, horizon, 2], preds[i, horizon, 3]
        for k in range(horizon):
            for d in range(4):
                preds[i, k, d] = preds[i, k + 1, d]
        preds[i, horizon, 0] = px + v * np.cos(theta) * dt
        preds[i, horizon, 1] = py + v * np.sin(theta) * dt
        preds[i, horizon, 2] = theta + plans[i, horizon - 1, 1] * dt
        preds[i, horizon, 3] = v + plans[i, horizon - 1, 0] * dt


@njit
def _robot_terms(i: int, static: tuple, couplings: tuple, team: tuple, shared: tuple) -> tuple:
    """Robot ``i``'s terms tuple, reference (T, 4) and samples (T,); its nearest sample updated."""
    tracks, track_ptr, center_yaw, center_kappa = static[0], static[1], static[2], static[3]
    terms_settings = static[4]
    unlock_leader, unlock_gap, boost_leader, boost_offset, last_index = static[8]
    c_ptr, c_other, c_rel, c_w = couplings
    measured, nearest = team[0], team[2]
    preds, indices = shared[0], shared[1]
    horizon = indices.shape[1]
    a, b = track_ptr[i], track_ptr[i + 1]
    track = (tracks[0, a:b], tracks[1, a:b], tracks[2, a:b], tracks[3, a:b], tracks[4, a:b],
             center_yaw, center_kappa)
    lead = unlock_leader[i]
    lead_i = lead if lead >= 0 else i
    boost = boost_leader[i]
    boost_i = boost if boost >= 0 else i
    nav = (nearest[i], indices[lead_i], last_index[lead_i], unlock_gap[i], lead >= 0,
           boost >= 0, measured[boost_i, :2].copy(), boost_offset[i].copy())
    others = c_other[c_ptr[i] : c_ptr[i + 1]]
    k_c = others.shape[0]
    coupling = (preds[others], indices[others], last_index[others], c_rel[c_ptr[i] : c_ptr[i + 1]].copy(),
                c_w[c_ptr[i] : c_ptr[i + 1]].copy())
    m = OWN + 3 * k_c
    out = (np.empty((horizon, m, 4)), np.empty((horizon, m)), np.empty((horizon, m)), np.empty((horizon, m)),
           np.empty((horizon, 4)), np.empty(horizon, dtype=np.int64))
    nearest[i] = fill_robot_terms(measured[i].copy(), track, nav, coupling, terms_settings, out)
    return out


@njit
def team_step(static: tuple, couplings: tuple, team: tuple, shared: tuple, out: tuple, qp: tuple) -> None:
    """Advance every robot's plan one control step (see the module docstring for the arguments)."""
    qp_params, loop, order, separation = static[5], static[6], static[7], static[9]
    measured, u_prev, _nearest, in_row, has_plan = team
    preds, indices, plans = shared
    u_out, ref_out, pred_out, it_out, fail_out, fb_out = out
    B, ws, solver = qp
    horizon = indices.shape[1]
    A = np.empty((horizon, 4, 4))
    C = np.empty((horizon, 4))
    x_bar = np.empty((horizon + 1, 4))
    u_bar = np.empty((horizon, 2))
    shift_shared(preds, plans, loop[0])
    grid = neighbour_grid(measured, separation[3])  # the robots within reach of each other, found by cells
    for oi in range(order.shape[0]):
        i = order[oi]
        rows, targets, weights, deadband, ref, idx = _robot_terms(i, static, couplings, team, shared)
        if separation[0] > 0.0:
            ineq_rows, ineq_upper = fill_separation(i, measured, preds, separation[1:], grid)
        else:
            ineq_rows, ineq_upper = np.zeros((horizon, 0, 4)), np.zeros((horizon, 0))
        # warm start: the last plan shifted by one step, or zeros
        for k in range(horizon):
            src = min(k + 1, horizon - 1)
            for j in range(2):
                u_bar[k, j] = plans[i, src, j] if has_plan[i] else 0.0
        x0 = measured[i].copy()
        up = u_prev[i].copy()
        params = qp_params[i]
        iterations, failures, solved = iterate(
            (x0, up), (rows, targets, weights, deadband, ineq_rows, ineq_upper), (u_bar, x_bar), (A, B, C),
            (params[:11], ws, solver), loop,
        )
        fb = 0
        if solved:
            in_row[i] = 0
        else:
            in_row[i] += 1
            fb = 1 if has_plan[i] and in_row[i] < horizon else 2
            fallback_plan(u_bar, up, x0, params, fb == 2)
            rollout_into(x0, u_bar, loop[0], x_bar)
        has_plan[i] = True
        plans[i] = u_bar
        preds[i] = x_bar
        indices[i] = idx
        u_out[i] = u_bar[0]
        ref_out[i] = ref[0]
        pred_out[i] = x_bar
        it_out[i] = iterations
        fail_out[i] = failures
        fb_out[i] = fb
