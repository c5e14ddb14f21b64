"""The cost terms of eq. 8 as weighted least-squares rows on the predicted states.

Each function returns :class:`StateTerms` over the horizon's states
``x_1 .. x_T``; a robot's cost is their concatenation plus the input terms.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.qp.problem import STATE_SIZE, StateTerms


def tracking_terms(reference: np.ndarray, q: np.ndarray, qf: np.ndarray) -> StateTerms:
    """``||x_k - x_ref_k||_Q^2`` for ``k < T`` and ``||x_T - x_ref_T||_Qf^2``.

    Parameters
    ----------
    reference : ndarray, shape (T, 4)
        Reference states.
    q, qf : ndarray, shape (4,)
        Diagonal stage and terminal weights.
    """
    horizon = reference.shape[0]
    rows = np.zeros((horizon, STATE_SIZE, STATE_SIZE))
    diagonal = np.arange(STATE_SIZE)
    rows[:, diagonal, diagonal] = 1.0
    weights = np.empty((horizon, STATE_SIZE))
    weights[:] = q
    weights[-1] = qf
    return StateTerms(rows=rows, targets=np.array(reference, dtype=float), weights=weights)


def lateral_terms(reference: np.ndarray, path_yaw: np.ndarray, weight: float) -> StateTerms:
    """Cross-track error ``-sin(psi) (x - x_ref) + cos(psi) (y - y_ref)``, squared and weighted.

    Parameters
    ----------
    reference : ndarray, shape (T, 4)
        Reference states (positions used).
    path_yaw : ndarray, shape (T,)
        Path tangent ``psi`` at each reference (rad).
    weight : float
        Lateral error weight (1/m^2).
    """
    horizon = reference.shape[0]
    rows = np.zeros((horizon, 1, STATE_SIZE))
    normal_x, normal_y = -np.sin(path_yaw), np.cos(path_yaw)
    rows[:, 0, 0] = normal_x
    rows[:, 0, 1] = normal_y
    targets = (normal_x * reference[:, 0] + normal_y * reference[:, 1])[:, None]
    return StateTerms(rows=rows, targets=targets, weights=np.full((horizon, 1), float(weight)))


def _component_terms(reference: np.ndarray, component: int, weight: float) -> StateTerms:
    """``w (x_k[component] - reference_k)^2``: one row per step on one state component."""
    horizon = reference.shape[0]
    rows = np.zeros((horizon, 1, STATE_SIZE))
    rows[:, 0, component] = 1.0
    return StateTerms(
        rows=rows,
        targets=np.array(reference, dtype=float).reshape(horizon, 1),
        weights=np.full((horizon, 1), float(weight)),
    )


def velocity_terms(reference_speed: np.ndarray, weight: float) -> StateTerms:
    """``w (v_k - v_ref_k)^2`` (m/s)."""
    return _component_terms(reference_speed, 3, weight)


def formation_terms(
    target_xy: np.ndarray,
    target_theta: np.ndarray,
    w_x: float,
    w_y: float,
    w_theta: float,
    frame_yaw: np.ndarray | None = None,
    deadband_m: float = 0.0,
) -> StateTerms:
    """``w_x (x - x_t)^2 + w_y (y - y_t)^2 + w_theta (theta - theta_t)^2`` (eqs. 16-18).

    Parameters
    ----------
    target_xy : ndarray, shape (T, 2)
        Where the robot should be: the other robot's predicted position plus
        the rotated, relaxed offset (m).
    target_theta : ndarray, shape (T,)
        The other robot's predicted heading (rad), used when ``w_theta > 0``.
    frame_yaw : ndarray, shape (T,), optional
        When given, ``w_x`` weighs the along-track and ``w_y`` the cross-track
        component of the deviation in a frame turned by this heading (rad),
        instead of the global x and y components the paper weighs.
    deadband_m : float, optional
        Half-width of the allowed window on the x and y rows (m; default 0,
        off): a deviation within ``deadband_m`` costs nothing, beyond it only
        the excess is squared (see :class:`StateTerms`). The window is a box
        in the rows' frame (global, or the ``frame_yaw`` frame), per component;
        the heading row never has one.

    Raises
    ------
    ValueError
        When ``deadband_m`` is negative or not finite.
    """
    if not (np.isfinite(deadband_m) and deadband_m >= 0):
        raise ValueError(f"deadband_m must be a finite half-width >= 0 m, got {deadband_m!r}")
    horizon = target_xy.shape[0]
    rows = np.zeros((horizon, 3, STATE_SIZE))
    targets = np.empty((horizon, 3))
    if frame_yaw is None:
        rows[:, 0, 0] = 1.0
        rows[:, 1, 1] = 1.0
        targets[:, :2] = target_xy
    else:
        c, s = np.cos(frame_yaw), np.sin(frame_yaw)
        rows[:, 0, 0], rows[:, 0, 1] = c, s
        rows[:, 1, 0], rows[:, 1, 1] = -s, c
        targets[:, 0] = c * target_xy[:, 0] + s * target_xy[:, 1]
        targets[:, 1] = -s * target_xy[:, 0] + c * target_xy[:, 1]
    rows[:, 2, 2] = 1.0
    targets[:, 2] = target_theta
    weights = np.empty((horizon, 3))
    weights[:] = (w_x, w_y, w_theta)
    deadband = None
    if deadband_m > 0:
        deadband = np.zeros((horizon, 3))
        deadband[:, :2] = deadband_m
    return StateTerms(rows=rows, targets=targets, weights=weights, deadband=deadband)


def heading_terms(reference_yaw: np.ndarray, weight: float) -> StateTerms:
    """``w (theta_k - theta_ref_k)^2`` (rad): the authors' scripts' extra heading row.

    Both scripts, ``linear_mpc_control``: ``cost += 1000.0 *
    cvxpy.square(x[2, t] - xref[2, t])``, on top of ``Q``'s yaw weight.
    """
    return _component_terms(reference_yaw, 2, weight)


def speed_matching_terms(
    leader_xy: np.ndarray,
    offset: np.ndarray,
    reference_speed: np.ndarray,
    gain: float,
    bias: float,
    weight: float,
) -> StateTerms:
    """Single-Leader.py's "dynamic speed matching" as one row per step.

    The script's ``v_error = x[3, t] - target_speed`` with ``target_speed =
    v_ref + gain * (-(p - p_leader) . d) + bias * |d|``, ``p`` the robot's
    position (a decision variable), ``p_leader`` the leader's prediction and
    ``d`` the formation offset to the leader *unrotated* (its
    ``dx_target, dy_target``). Moved to one side, the row is
    ``gain d_x x + gain d_y y + v`` with target
    ``v_ref + gain (p_leader . d) + bias |d|``.

    Parameters
    ----------
    leader_xy : ndarray, shape (T, 2)
        The leader's predicted positions (m).
    offset : ndarray, shape (2,)
        ``d``, the robot's formation offset from its leader (m).
    reference_speed : ndarray, shape (T,)
        ``v_ref`` (m/s).
    gain, bias : float
        Gains (1/s) (the script: 1.5 and 0.5).
    weight : float
        Row weight (s^2/m^2) (the script: 10).
    """
    horizon = reference_speed.shape[0]
    d = np.asarray(offset, dtype=float)
    rows = np.zeros((horizon, 1, STATE_SIZE))
    rows[:, 0, 0] = gain * d[0]
    rows[:, 0, 1] = gain * d[1]
    rows[:, 0, 3] = 1.0
    target = reference_speed + gain * (leader_xy @ d) + bias * float(np.hypot(*d))
    weights = np.full((horizon, 1), float(weight))
    return StateTerms(rows=rows, targets=target.reshape(horizon, 1), weights=weights)
