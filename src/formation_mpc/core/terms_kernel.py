"""One robot's reference and cost rows in a single compiled kernel.

The same computation as :meth:`TeamPlanner.robot_terms_reference` with
:mod:`formation_mpc.control.reference` and :mod:`formation_mpc.control.costs`
(the readable reference, which stays the definition): nearest sample,
look-ahead, path unlocking, speed boost, reference states, then the tracking,
lateral, velocity and formation rows (with their dead-band) at the offsets of
:mod:`formation_mpc.control.layout`, written into preallocated arrays. Tests
check it against the reference at every step of real runs.

Arguments are packed (see :func:`fill_robot_terms`): the robot's track once
per run, its navigation links and couplings per step, the settings once per run.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.layout import COUPLING_ROWS, FORMATION, LATERAL, TRACKING, VELOCITY
from formation_mpc.core.jit import njit

CFG = (
    "dt", "ds", "unlock_gain", "boost_gain", "boost_cap", "v_max", "w_lateral", "w_velocity",
    "relax_sx", "relax_sy", "deadband_m", "q0", "q1", "q2", "q3", "qf0", "qf1", "qf2", "qf3",
)
"""Slots of the float settings array ``cfg``."""
ICFG = ("search_window", "lookahead_measured", "lookahead_max_samples", "frame_path")
"""Slots of the integer settings array ``icfg``."""


@njit
def _reference_indices(x: np.ndarray, track: tuple, nav: tuple, cfg: np.ndarray, icfg: np.ndarray,
                       idx: np.ndarray) -> int:
    """Nearest sample (searched ahead of ``nav[0]``), then the look-ahead samples, unlocked, into ``idx``."""
    px, py, speed = track[0], track[1], track[3]
    center_kappa = track[6]
    start, lead_idx, lead_last, unlock_gap, has_unlock = nav[0], nav[1], nav[2], nav[3], nav[4]
    last = px.shape[0] - 1
    stop = min(last + 1, start + icfg[0] + 1)
    nearest = start
    best = np.inf
    for j in range(start, stop):
        dx = px[j] - x[0]
        dy = py[j] - x[1]
        d = dx * dx + dy * dy
        if d < best:
            best = d
            nearest = j
    v_look = x[3] if icfg[1] else speed[nearest]
    v_look = max(v_look, 0.0)
    for k in range(idx.shape[0]):
        ahead = int(np.rint(v_look * (k + 1) * cfg[0] / cfg[1]))
        i = min(nearest + min(ahead, icfg[2]), last)
        if has_unlock:
            kappa = center_kappa[min(lead_idx[k], lead_last)]
            shift = min(cfg[2] * abs(kappa), unlock_gap)
            limit = lead_idx[k] - int(np.rint((unlock_gap - shift) / cfg[1]))
            i = min(i, max(limit, 0))
        idx[k] = i
    return nearest


@njit
def _boost(x: np.ndarray, nearest: int, track: tuple, nav: tuple, cfg: np.ndarray) -> float:
    """Speed boost (m/s) from the along-track lag behind the boost leader's offset point."""
    has_boost, boost_position, boost_offset = nav[5], nav[6], nav[7]
    if not has_boost:
        return 0.0
    yaw = track[5][nearest]
    c, s = np.cos(yaw), np.sin(yaw)
    tx = boost_position[0] + (c * boost_offset[0] - s * boost_offset[1])
    ty = boost_position[1] + (s * boost_offset[0] + c * boost_offset[1])
    lag = (tx - x[0]) * c + (ty - x[1]) * s
    return min(max(cfg[3] * lag, 0.0), cfg[4])


@njit
def _own_rows(x: np.ndarray, boost: float, track: tuple, cfg: np.ndarray, out: tuple) -> None:
    """Reference states and the tracking, lateral and velocity rows."""
    px, py, pyaw, speed, speed_cap, center_yaw = track[0], track[1], track[2], track[3], track[4], track[5]
    rows, targets, weights, _deadband, ref, idx = out
    horizon = idx.shape[0]
    two_pi = 2.0 * np.pi
    wrap = two_pi * np.rint((pyaw[idx[0]] - x[2]) / two_pi)
    for k in range(horizon):
        i = idx[k]
        v = speed[i]
        v = min(max(min(v + boost, speed_cap[i]), v), cfg[5])
        ref[k, 0] = px[i]
        ref[k, 1] = py[i]
        ref[k, 2] = pyaw[i] - wrap
        ref[k, 3] = v
        for d in range(4):
            rows[k, TRACKING + d, d] = 1.0
            targets[k, TRACKING + d] = ref[k, d]
            weights[k, TRACKING + d] = cfg[15 + d] if k == horizon - 1 else cfg[11 + d]
        psi = center_yaw[i]
        nx, ny = -np.sin(psi), np.cos(psi)
        rows[k, LATERAL, 0] = nx
        rows[k, LATERAL, 1] = ny
        targets[k, LATERAL] = nx * ref[k, 0] + ny * ref[k, 1]
        weights[k, LATERAL] = cfg[6]
        rows[k, VELOCITY, 3] = 1.0
        targets[k, VELOCITY] = v
        weights[k, VELOCITY] = cfg[7]


@njit
def _formation_rows(x: np.ndarray, track: tuple, coupling: tuple, cfg: np.ndarray, icfg: np.ndarray,
                    out: tuple) -> None:
    """One group of x, y, theta rows per coupling (eqs. 16-18), relaxed and rotated offsets, dead-band."""
    center_yaw, center_kappa = track[5], track[6]
    other_pred, other_idx, other_last, rel_offset, coupling_w = coupling
    rows, targets, weights, deadband, _ref, idx = out
    last = track[0].shape[0] - 1
    two_pi = 2.0 * np.pi
    for c_i in range(other_pred.shape[0]):
        theta_wrap = two_pi * np.rint((other_pred[c_i, 1, 2] - x[2]) / two_pi)
        r = FORMATION + COUPLING_ROWS * c_i
        for k in range(idx.shape[0]):
            mid = min((idx[k] + min(other_idx[c_i, k], other_last[c_i])) // 2, last)
            kappa = center_kappa[mid]
            along = rel_offset[c_i, 0] * (1.0 + kappa * cfg[8])
            lateral = rel_offset[c_i, 1] * (1.0 + kappa * cfg[9])
            c, s = np.cos(center_yaw[mid]), np.sin(center_yaw[mid])
            tx = other_pred[c_i, k + 1, 0] + (c * along - s * lateral)
            ty = other_pred[c_i, k + 1, 1] + (s * along + c * lateral)
            if icfg[3]:
                rows[k, r, 0], rows[k, r, 1] = c, s
                rows[k, r + 1, 0], rows[k, r + 1, 1] = -s, c
                targets[k, r] = c * tx + s * ty
                targets[k, r + 1] = -s * tx + c * ty
            else:
                rows[k, r, 0] = 1.0
                rows[k, r + 1, 1] = 1.0
                targets[k, r] = tx
                targets[k, r + 1] = ty
            rows[k, r + 2, 2] = 1.0
            targets[k, r + 2] = other_pred[c_i, k + 1, 2] - theta_wrap
            for d in range(3):
                weights[k, r + d] = coupling_w[c_i, d]
            deadband[k, r] = cfg[10]
            deadband[k, r + 1] = cfg[10]


@njit
def fill_robot_terms(
    x: np.ndarray, track: tuple, nav: tuple, coupling: tuple, settings: tuple, out: tuple
) -> int:
    """Fill one robot's reference and state terms; return its nearest sample.

    Parameters
    ----------
    x : ndarray, shape (4,)
        Measured state.
    track : tuple
        ``(px, py, pyaw, speed, speed_cap)`` of the robot's own path (it ends
        at sample ``len(px) - 1``), then the centerline's ``(yaw, curvature)``.
    nav : tuple
        ``(start, lead_idx (T,), lead_last, unlock_gap, has_unlock,
        has_boost, boost_position (2,), boost_offset (2,))``.
    coupling : tuple
        ``(other_pred (K, T + 1, 4), other_idx (K, T), other_last (K,),
        rel_offset (K, 2), weights (K, 3))``.
    settings : tuple
        ``(cfg, icfg)``: see :data:`CFG` and :data:`ICFG`.
    out : tuple
        ``(rows (T, m, 4), targets, weights, deadband (T, m), ref (T, 4), idx (T,))``,
        ``m = 6 + 3 K``.
    """
    cfg, icfg = settings
    rows, _targets, _weights, deadband, _ref, idx = out
    nearest = _reference_indices(x, track, nav, cfg, icfg, idx)
    boost = _boost(x, nearest, track, nav, cfg)
    rows[:] = 0.0
    deadband[:] = 0.0
    _own_rows(x, boost, track, cfg, out)
    _formation_rows(x, track, coupling, cfg, icfg, out)
    return nearest
