"""One robot's reference and cost rows in a single compiled kernel.

The same computation as :meth:`Simulation.robot_terms` with
:mod:`formation_mpc.control.reference` and :mod:`formation_mpc.control.costs` (the readable
reference, which stays the definition): nearest sample, look-ahead, path
unlocking, speed boost, reference states, then the tracking, lateral,
velocity and formation rows, written into preallocated arrays. It runs
interpreted without numba; tests check it against the reference at every
step of the paper scenarios.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit


@njit
def fill_robot_terms(
    x: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    pyaw: np.ndarray,
    speed: np.ndarray,
    speed_cap: np.ndarray,
    center_yaw: np.ndarray,
    center_kappa: np.ndarray,
    start: int,
    window: int,
    dt: float,
    ds: float,
    look_measured: bool,
    max_samples: int,
    has_unlock: bool,
    lead_idx: np.ndarray,
    lead_last: int,
    unlock_gap: float,
    unlock_gain: float,
    has_boost: bool,
    boost_position: np.ndarray,
    boost_offset: np.ndarray,
    boost_gain: float,
    boost_cap: float,
    v_max: float,
    q: np.ndarray,
    qf: np.ndarray,
    w_lateral: float,
    w_velocity: float,
    other_pred: np.ndarray,
    other_idx: np.ndarray,
    other_last: np.ndarray,
    rel_offset: np.ndarray,
    coupling_w: np.ndarray,
    sx: float,
    sy: float,
    frame_path: bool,
    rows: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    ref: np.ndarray,
    idx: np.ndarray,
) -> int:
    """Fill ``rows`` (T, m, 4), ``targets`` and ``weights`` (T, m), ``ref`` (T, 4), ``idx`` (T,).

    ``m = 6 + 3 K`` for ``K`` couplings. Track arrays are the robot's own
    (its path ends at sample ``len(px) - 1``); ``center_yaw`` and
    ``center_kappa`` are the centerline's, shared by every robot. Returns the
    nearest sample.
    """
    horizon = idx.shape[0]
    last = px.shape[0] - 1
    two_pi = 2.0 * np.pi
    # nearest sample, searched ahead of `start` only
    stop = min(last + 1, start + window + 1)
    nearest = start
    best = np.inf
    for j in range(start, stop):
        dx = px[j] - x[0]
        dy = py[j] - x[1]
        d = dx * dx + dy * dy
        if d < best:
            best = d
            nearest = j
    v_look = x[3] if look_measured else speed[nearest]
    v_look = max(v_look, 0.0)
    for k in range(horizon):
        ahead = int(np.rint(v_look * (k + 1) * dt / ds))
        i = nearest + min(ahead, max_samples)
        i = min(i, last)
        if has_unlock:
            kappa = center_kappa[min(lead_idx[k], lead_last)]
            shift = min(unlock_gain * abs(kappa), unlock_gap)
            limit = lead_idx[k] - int(np.rint((unlock_gap - shift) / ds))
            i = min(i, max(limit, 0))
        idx[k] = i
    boost = 0.0
    if has_boost:
        yaw = center_yaw[nearest]
        c, s = np.cos(yaw), np.sin(yaw)
        tx = boost_position[0] + (c * boost_offset[0] - s * boost_offset[1])
        ty = boost_position[1] + (s * boost_offset[0] + c * boost_offset[1])
        lag = (tx - x[0]) * c + (ty - x[1]) * s
        boost = min(max(boost_gain * lag, 0.0), boost_cap)
    wrap = two_pi * np.rint((pyaw[idx[0]] - x[2]) / two_pi)
    rows[:] = 0.0
    n_coupling = other_pred.shape[0]
    for k in range(horizon):
        i = idx[k]
        v = speed[i]
        v = min(max(min(v + boost, speed_cap[i]), v), v_max)
        ref[k, 0] = px[i]
        ref[k, 1] = py[i]
        ref[k, 2] = pyaw[i] - wrap
        ref[k, 3] = v
        # tracking
        for d in range(4):
            rows[k, d, d] = 1.0
            targets[k, d] = ref[k, d]
            weights[k, d] = qf[d] if k == horizon - 1 else q[d]
        # lateral error
        psi = center_yaw[i]
        nx, ny = -np.sin(psi), np.cos(psi)
        rows[k, 4, 0] = nx
        rows[k, 4, 1] = ny
        targets[k, 4] = nx * ref[k, 0] + ny * ref[k, 1]
        weights[k, 4] = w_lateral
        # velocity
        rows[k, 5, 3] = 1.0
        targets[k, 5] = v
        weights[k, 5] = w_velocity
    for c_i in range(n_coupling):
        theta_wrap = two_pi * np.rint((other_pred[c_i, 1, 2] - x[2]) / two_pi)
        for k in range(horizon):
            mid = (idx[k] + min(other_idx[c_i, k], other_last[c_i])) // 2
            mid = min(mid, last)
            kappa = center_kappa[mid]
            along = rel_offset[c_i, 0] * (1.0 + kappa * sx)
            lateral = rel_offset[c_i, 1] * (1.0 + kappa * sy)
            yaw = center_yaw[mid]
            c, s = np.cos(yaw), np.sin(yaw)
            tx = other_pred[c_i, k + 1, 0] + (c * along - s * lateral)
            ty = other_pred[c_i, k + 1, 1] + (s * along + c * lateral)
            r = 6 + 3 * c_i
            if frame_path:
                rows[k, r, 0] = c
                rows[k, r, 1] = s
                rows[k, r + 1, 0] = -s
                rows[k, r + 1, 1] = c
                targets[k, r] = c * tx + s * ty
                targets[k, r + 1] = -s * tx + c * ty
            else:
                rows[k, r, 0] = 1.0
                rows[k, r + 1, 1] = 1.0
                targets[k, r] = tx
                targets[k, r + 1] = ty
            rows[k, r + 2, 2] = 1.0
            targets[k, r + 2] = other_pred[c_i, k + 1, 2] - theta_wrap
            weights[k, r] = coupling_w[c_i, 0]
            weights[k, r + 1] = coupling_w[c_i, 1]
            weights[k, r + 2] = coupling_w[c_i, 2]
    return nearest
