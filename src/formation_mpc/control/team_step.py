"""The whole team's control step in one compiled call.

For every robot in the strategy's solve order (leaders first): its reference
and cost rows (:func:`~formation_mpc.control.terms_kernel.fill_robot_terms`), its
separation rows (:func:`~formation_mpc.core.separation_kernel.fill_separation`),
the re-linearization loop with DAQP's C solver
(:func:`~formation_mpc.core.robot_step.iterate`), the fallback plan when no QP
succeeded, and its new prediction shared with the robots solved after it. The
readable definition is :meth:`formation_mpc.control.team.TeamPlanner.plan` over
:class:`~formation_mpc.control.controller.RobotController` (tests check both
agree at every step).

Arguments (packed by :class:`formation_mpc.control.team_core.TeamCore`):

* ``static``: ``(tracks (5, L), track_ptr (n + 1,), center_yaw, center_kappa,
  terms_settings, qp_params (n, 11), loop, order (n,), links, separation, is_user (n,))``,
  with ``links = (unlock_leader, unlock_gap, boost_leader, boost_offset, last_index)``,
  ``separation = [on, d, activation, reach]`` and ``is_user`` the robots a user controller
  drives: their step, made in Python before the call
  (:meth:`~formation_mpc.control.team.TeamPlanner.user_step`: the input in ``out``'s inputs,
  held over the horizon, its rollout and reference in ``out``'s, its nearest sample in
  ``nearest``), is published in the solve order in place of a QP;
* ``couplings``: ``(ptr (n + 1,), other (K,), rel (K, 2), weights (K, 3))``;
* ``team``: ``(measured (n, 4), u_prev (n, 2), nearest (n,), fallbacks_in_row (n,), has_plan (n,))``;
* ``shared``: ``(predictions (n, T + 1, 4), indices (n, T), plans (n, T, 2))``;
* ``out``: ``(inputs (n, 2), references (n, 4), predictions (n, T + 1, 4),
  iterations (n,), failures (n,), fallback (n,))`` with fallback 0 none, 1
  shifted, 2 brake;
* ``qp``: ``(B (T, 4, 2), ws, solver, buffers)``, ``buffers`` from :func:`team_buffers`.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.layout import term_rows
from formation_mpc.control.terms_kernel import fill_robot_terms
from formation_mpc.core.jit import njit, njit_borrowing, njit_inline
from formation_mpc.core.model_kernels import euler_step, rollout_into
from formation_mpc.core.robot_step import iterate
from formation_mpc.core.separation_kernel import (
    MAX_NEIGHBOURS,
    neighbour_buffers,
    neighbour_grid_into,
    separation_rows_into,
)

OWN = term_rows(0)


@njit_borrowing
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


@njit_borrowing
def shift_shared(preds: np.ndarray, plans: np.ndarray, dt: float) -> None:
    """Move every prediction (n, T + 1, 4) on by one step, its last state advanced by its plan's last input.

    :meth:`formation_mpc.control.team.TeamPlanner.shift_shared` with
    :func:`formation_mpc.world.model.step`, in place.
    """
    horizon = plans.shape[1]
    for i in range(preds.shape[0]):
        theta = preds[i, horizon, 2]
        last = (preds[i, horizon, 0], preds[i, horizon, 1], theta, preds[i, horizon, 3])
        for k in range(horizon):
            for d in range(4):
                preds[i, k, d] = preds[i, k + 1, d]
        nxt = euler_step(last, np.cos(theta), np.sin(theta), plans[i], horizon - 1, dt)
        preds[i, horizon, 0], preds[i, horizon, 1], preds[i, horizon, 2], preds[i, horizon, 3] = nxt


@njit
def scratch_for(horizon: int, rows: int, couplings: int) -> tuple:
    """One robot's term buffers ``(rows (T, m, 4), targets, weights, deadband (T, m), ref (T, 4), idx (T,),
    path_yaw (T,))`` and its couplings' ``(other_pred (K, T + 1, 4), other_idx (K, T), other_last (K,),
    rel (K, 2), weights (K, 3))`` for up to ``m`` rows and ``K`` couplings: written afresh for every robot.

    Views of two allocations (one of floats, one of integers), not twelve.
    """
    a, b = horizon * rows, couplings * (horizon + 1) * 4
    f = np.empty(7 * a + 5 * horizon + b + 5 * couplings)
    ints = np.empty(horizon + couplings * (horizon + 1), dtype=np.int64)
    c = 7 * a + 5 * horizon
    terms = (f[: 4 * a].reshape((horizon, rows, 4)), f[4 * a : 5 * a].reshape((horizon, rows)),
             f[5 * a : 6 * a].reshape((horizon, rows)), f[6 * a : 7 * a].reshape((horizon, rows)),
             f[7 * a : 7 * a + 4 * horizon].reshape((horizon, 4)), ints[:horizon], f[c - horizon : c])
    k, r = horizon + couplings * horizon, c + b + 2 * couplings
    coupling = (f[c : c + b].reshape((couplings, horizon + 1, 4)),
                ints[horizon:k].reshape((couplings, horizon)), ints[k : k + couplings],
                f[c + b : r].reshape((couplings, 2)), f[r : r + 3 * couplings].reshape((couplings, 3)))
    return terms, coupling


@njit
def robot_buffers(horizon: int) -> tuple:
    """One robot's model and plan buffers ``(A (T, 4, 4), C (T, 4), x_bar (T + 1, 4), u_bar (T, 2),
    x0 (4,), u_prev (2,))`` and its separation rows' ``(rows, upper)`` (flat, for up to
    ``MAX_NEIGHBOURS`` neighbours; :func:`~formation_mpc.core.separation_kernel.separation_rows_into`),
    views of one allocation: written afresh for every robot."""
    t = horizon
    s = t * MAX_NEIGHBOURS
    f = np.empty(16 * t + 4 * t + 4 * (t + 1) + 2 * t + 6 + 5 * s)
    c, x, u, z = 16 * t, 20 * t, 24 * t + 4, 26 * t + 4
    model = (f[:c].reshape((t, 4, 4)), f[c:x].reshape((t, 4)), f[x:u].reshape((t + 1, 4)),
             f[u:z].reshape((t, 2)), f[z : z + 4], f[z + 4 : z + 6])
    return model, (f[z + 6 : z + 6 + 4 * s], f[z + 6 + 4 * s : z + 6 + 5 * s])


@njit_inline
def _couplings_into(i: int, couplings: tuple, last_index: np.ndarray, shared: tuple, buf: tuple) -> tuple:
    """Robot ``i``'s couplings gathered into ``buf`` (:func:`scratch_for`); the used leading part of each."""
    c_ptr, c_other, c_rel, c_w = couplings
    preds, indices = shared[0], shared[1]
    other_pred, other_idx, other_last, rel, w = buf
    a = c_ptr[i]
    k_c = c_ptr[i + 1] - a
    for c in range(k_c):
        j = c_other[a + c]
        for k in range(other_idx.shape[1]):
            other_idx[c, k] = indices[j, k]
            for d in range(4):
                other_pred[c, k, d] = preds[j, k, d]
        for d in range(4):
            other_pred[c, -1, d] = preds[j, -1, d]
        other_last[c] = last_index[j]
        rel[c, 0], rel[c, 1] = c_rel[a + c, 0], c_rel[a + c, 1]
        w[c, 0], w[c, 1], w[c, 2] = c_w[a + c, 0], c_w[a + c, 1], c_w[a + c, 2]
    return other_pred[:k_c], other_idx[:k_c], other_last[:k_c], rel[:k_c], w[:k_c]


@njit_inline
def _robot_terms(i: int, static: tuple, couplings: tuple, team: tuple, shared: tuple, scratch: tuple) -> None:
    """Robot ``i``'s reference, samples and cost rows into ``scratch[0]``; its nearest sample updated.

    Rows past the robot's own (``OWN + 3 K``) keep weight 0, so they add nothing.
    """
    tracks, track_ptr, center_yaw, center_kappa = static[0], static[1], static[2], static[3]
    unlock_leader, unlock_gap, boost_leader, boost_offset, last_index = static[8]
    measured, nearest = team[0], team[2]
    a, b = track_ptr[i], track_ptr[i + 1]
    track = (tracks[0, a:b], tracks[1, a:b], tracks[2, a:b], tracks[3, a:b], tracks[4, a:b],
             center_yaw, center_kappa)
    lead = unlock_leader[i]
    lead_i = lead if lead >= 0 else i
    boost = boost_leader[i]
    boost_i = boost if boost >= 0 else i
    nav = (nearest[i], shared[1][lead_i], last_index[lead_i], unlock_gap[i], lead >= 0,
           boost >= 0, measured[boost_i, :2], boost_offset[i])
    coupling = _couplings_into(i, couplings, last_index, shared, scratch[1])
    out = scratch[0]
    out[2][:] = 0.0  # rows beyond this robot's weigh nothing
    nearest[i] = fill_robot_terms(measured[i], track, nav, coupling, static[4], out)


@njit_inline
def _warm_start(i: int, team: tuple, shared: tuple, model: tuple) -> None:
    """Robot ``i``'s measured state and last input into ``model``'s ``x0``, ``u_prev``, and its warm start,
    the last plan shifted by one step (or zeros), into its ``u_bar``."""
    measured, u_prev, has_plan = team[0], team[1], team[4]
    plans = shared[2]
    u_bar, x0, up = model[3], model[4], model[5]
    horizon = u_bar.shape[0]
    for k in range(horizon):
        src = min(k + 1, horizon - 1)
        for j in range(2):
            u_bar[k, j] = plans[i, src, j] if has_plan[i] else 0.0
    for d in range(4):
        x0[d] = measured[i, d]
    up[0], up[1] = u_prev[i, 0], u_prev[i, 1]


@njit_inline
def _publish(i: int, result: tuple, shared: tuple, out: tuple, model: tuple, terms: tuple) -> None:
    """Robot ``i``'s plan, prediction and samples into ``shared``, and its step's ``result = (iterations,
    failures, fallback)`` with its first input and reference into ``out``."""
    preds, indices, plans = shared
    u_out, ref_out, pred_out, it_out, fail_out, fb_out = out
    x_bar, u_bar = model[2], model[3]
    ref, idx = terms[4], terms[5]
    for k in range(u_bar.shape[0]):
        plans[i, k, 0], plans[i, k, 1] = u_bar[k, 0], u_bar[k, 1]
        indices[i, k] = idx[k]
    for k in range(x_bar.shape[0]):
        for d in range(4):
            preds[i, k, d] = x_bar[k, d]
            pred_out[i, k, d] = x_bar[k, d]
    u_out[i, 0], u_out[i, 1] = u_bar[0, 0], u_bar[0, 1]
    for d in range(4):
        ref_out[i, d] = ref[0, d]
    it_out[i], fail_out[i], fb_out[i] = result


@njit_borrowing
def _plan_robots(static: tuple, couplings: tuple, team: tuple, shared: tuple, out: tuple, qp: tuple,
                 buffers: tuple) -> None:
    """Every robot in the solve order: terms, separation rows, the re-linearization loop, the fallback
    when no QP succeeded, and its results published (:func:`_publish`). ``buffers = (scratch, model,
    separation buffers, grid)`` (:func:`scratch_for`, :func:`robot_buffers`, :func:`neighbour_grid`);
    nothing is allocated here, so no reference is counted."""
    qp_params, loop, order, separation = static[5], static[6], static[7], static[9]
    measured, in_row, has_plan = team[0], team[3], team[4]
    preds = shared[0]
    B, ws, solver = qp[0], qp[1], qp[2]
    scratch, model, sep_buffers, grid = buffers
    A, C, x_bar, u_bar, x0, up = model
    rows, targets, weights, deadband = scratch[0][0], scratch[0][1], scratch[0][2], scratch[0][3]
    horizon = u_bar.shape[0]
    is_user = static[10]
    for oi in range(order.shape[0]):
        i = order[oi]
        if is_user[i]:
            _publish_user(i, team[2], shared, out)
            continue
        _robot_terms(i, static, couplings, team, shared, scratch)
        if separation[0] > 0.0:
            sep = separation[1:]
            ineq_rows, ineq_upper = separation_rows_into(i, measured, preds, sep, grid, sep_buffers)
        else:
            ineq_rows = sep_buffers[0][:0].reshape((horizon, 0, 4))
            ineq_upper = sep_buffers[1][:0].reshape((horizon, 0))
        _warm_start(i, team, shared, model)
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
        _publish(i, (iterations, failures, fb), shared, out, model, scratch[0])


@njit_inline
def _publish_user(i: int, nearest: np.ndarray, shared: tuple, out: tuple) -> None:
    """A user-driven robot ``i``'s step, already in ``out`` (see ``static`` in the module docstring),
    into ``shared`` as :meth:`~formation_mpc.control.team.TeamPlanner.plan` publishes it: its input
    held over the horizon, its rollout, its nearest sample; no QP, no fallback."""
    preds, indices, plans = shared
    u_out, _ref_out, pred_out, it_out, fail_out, fb_out = out
    for k in range(plans.shape[1]):
        plans[i, k, 0], plans[i, k, 1] = u_out[i, 0], u_out[i, 1]
        indices[i, k] = nearest[i]
    for k in range(preds.shape[1]):
        for d in range(4):
            preds[i, k, d] = pred_out[i, k, d]
    it_out[i], fail_out[i], fb_out[i] = 0, 0, 0


@njit
def team_buffers(n: int, horizon: int, couplings: int) -> tuple:
    """The team step's buffers for ``n`` robots, horizon ``T`` and up to ``couplings`` couplings per
    robot: ``(scratch, model, separation buffers, neighbour buffers)`` (:func:`scratch_for`,
    :func:`robot_buffers`, :func:`~formation_mpc.core.separation_kernel.neighbour_buffers`),
    allocated once per run and written afresh at every step."""
    scratch = scratch_for(horizon, OWN + 3 * couplings, couplings)
    model, sep_buffers = robot_buffers(horizon)
    return scratch, model, sep_buffers, neighbour_buffers(n)


@njit_borrowing
def team_step(static: tuple, couplings: tuple, team: tuple, shared: tuple, out: tuple, qp: tuple) -> None:
    """Advance every robot's plan one control step (see the module docstring for the arguments).

    Allocates nothing: its buffers are ``qp[3]`` (:func:`team_buffers`), so no reference is
    counted. Rows past a robot's couplings weigh nothing, so buffers for more couplings than
    a step's graph has (a hybrid run's largest) plan the same.
    """
    preds, plans = shared[0], shared[2]
    scratch, model, sep_buffers, neighbours = qp[3]
    shift_shared(preds, plans, static[6][0])
    # the robots within reach of each other, found by cells
    grid = neighbour_grid_into(team[0], static[9][3], neighbours)
    _plan_robots(static, couplings, team, shared, out, qp, (scratch, model, sep_buffers, grid))
