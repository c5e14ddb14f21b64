"""Per-robot reference over the horizon: look-ahead, path unlocking, speed boost.

Every robot tracks its own offset path, precomputed once with its speed
profile (:class:`RobotTrack`). Each control step picks the horizon's
reference samples ahead of the robot's nearest sample (:func:`reference_indices`)
and turns them into reference states (:func:`reference_states`).
"""

from __future__ import annotations

import numpy as np

from formation_mpc.world.path import nearest_index
from formation_mpc.world.track import RobotTrack


def progress_index(track: RobotTrack, position: np.ndarray, last: int, window: int) -> int:
    """Nearest sample of ``track`` to ``position``, searched ``window`` samples ahead of ``last``."""
    return nearest_index(track.path, position, last, window)


def reference_indices(
    nearest: int,
    lookahead_speed: float,
    horizon: int,
    dt: float,
    ds: float,
    max_samples: int,
    last_index: int,
    unlock_limit: np.ndarray | None = None,
) -> np.ndarray:
    """Reference sample of each horizon step ``k = 1 .. T``.

    ``nearest + round(v k dt / ds)``, at most ``max_samples`` beyond
    ``nearest``, at most the goal sample, and at most ``unlock_limit[k-1]``
    when the robot is unlocked by a leader (never below 0).

    Parameters
    ----------
    nearest : int
        The robot's nearest sample.
    lookahead_speed : float
        Speed that spaces the samples (m/s); negative values count as 0.
    horizon, dt, ds : int, float, float
        Horizon (steps), step (s), sample spacing (m).
    max_samples : int
        Look-ahead clamp (samples).
    last_index : int
        Goal sample.
    unlock_limit : ndarray, shape (T,) or None
        Furthest sample each step may reach (path unlocking).
    """
    k = np.arange(1, horizon + 1)
    ahead = np.rint(max(lookahead_speed, 0.0) * k * dt / ds).astype(int)
    idx = nearest + np.minimum(ahead, max_samples)
    idx = np.minimum(idx, last_index)
    if unlock_limit is not None:
        idx = np.minimum(idx, np.maximum(unlock_limit, 0))
    return idx


def unlock_limits(
    leader_indices: np.ndarray,
    leader_curvature: np.ndarray,
    gap_m: float,
    curvature_gain: float,
    ds: float,
) -> np.ndarray:
    """Furthest reference sample a rear robot may see at each horizon step (IV-F).

    The leader's reference samples minus ``gap_m``, moved forward by
    ``curvature_gain * |kappa|`` metres in curves (at most the whole gap).
    """
    shift = np.minimum(curvature_gain * np.abs(leader_curvature), gap_m)
    return leader_indices - np.rint((gap_m - shift) / ds).astype(int)


def along_track_lag(
    own_position: np.ndarray,
    target_position: np.ndarray,
    path_yaw: float,
) -> float:
    """How far (m) the robot is behind ``target_position`` along the path tangent."""
    delta = np.asarray(target_position) - np.asarray(own_position)
    return float(delta[0] * np.cos(path_yaw) + delta[1] * np.sin(path_yaw))


def speed_boost(lag_m: float, gain: float, cap: float) -> float:
    """Extra target speed (m/s) for a robot ``lag_m`` metres behind its leader (IV-E)."""
    return float(np.clip(gain * lag_m, 0.0, cap))


def reference_states(
    track: RobotTrack, indices: np.ndarray, heading: float, boost: float, v_max: float
) -> np.ndarray:
    """Reference states ``[x, y, theta, v]`` (T, 4) at ``indices``.

    The reference headings are shifted by the multiple of ``2 pi`` that brings
    the first within ``pi`` of ``heading`` (the robot's current heading), so
    no ``2 pi`` jump enters the cost. The speed boost
    never lifts a target above ``track.speed_cap`` (nor ``v_max``).
    """
    path = track.path
    yaw = path.yaw[indices]
    yaw = yaw - 2.0 * np.pi * np.round((yaw[0] - heading) / (2.0 * np.pi))
    v = track.speed[indices]
    v = np.minimum(np.maximum(np.minimum(v + boost, track.speed_cap[indices]), v), v_max)
    return np.column_stack([path.x[indices], path.y[indices], yaw, v])


def scripts_unlock_limit(
    leader_nearest: int,
    leader_curvature: float,
    offset_norm: float,
    samples: int,
    shift_gain: float,
    behind: bool,
    last_index: int,
) -> int:
    """The authors' scripts' unlock limit, one sample for the whole horizon (``unlock_rule = "scripts"``).

    ``max(0, leader_nearest - samples)``; for a robot behind its leader's
    row, plus ``round(offset_norm * kappa * shift_gain)`` with the *signed*
    centerline curvature ``kappa`` at the leader's nearest sample, at most
    ``last_index`` (both scripts' ``run_formation_simulation``: ``unlock_limit
    = max(0, target_inds[0] - 4)``, ``shift = int(round(offset_mag * kappa * 4))``
    for ``i in [2, 3]``).

    Parameters
    ----------
    leader_nearest : int
        The leader's nearest sample this step.
    leader_curvature : float
        Signed centerline curvature there (1/m).
    offset_norm : float
        The robot's distance from the formation centre (m).
    samples : int
        Samples behind the leader.
    shift_gain : float
        Curvature shift gain (m).
    behind : bool
        Whether the robot is behind its leader's row (only then is it shifted).
    last_index : int
        Largest sample index.
    """
    limit = max(0, int(leader_nearest) - int(samples))
    if behind:
        limit = min(last_index, limit + int(round(offset_norm * leader_curvature * shift_gain)))
    return limit


def adjusted_reference_speed(
    speed: np.ndarray,
    indices: np.ndarray,
    samples: int,
    floor: float,
    end_zero_samples: int,
    leader_floor: float,
) -> np.ndarray:
    """Reference speeds with the scripts' floors and zero end (m/s).

    ``max(v, floor)`` where ``index < samples - end_zero_samples``, 0 beyond
    (both scripts' ``calc_ref_trajectory``; Dual-Leader.py floors at 1.0,
    Single-Leader.py does not), then ``max(v, leader_floor)`` everywhere (the
    dual script's front robots, 2.5 m/s). With ``floor = 0``,
    ``end_zero_samples = 0`` and ``leader_floor = 0`` it returns ``speed``.

    Parameters
    ----------
    speed : ndarray, shape (T,)
        Reference speeds at ``indices`` (m/s).
    indices : ndarray, shape (T,)
        Reference samples.
    samples : int
        Number of samples of the robot's path.
    floor, leader_floor : float
        Floors (m/s).
    end_zero_samples : int
        Samples at the end with a zero reference speed.
    """
    v = np.asarray(speed, dtype=float)
    if end_zero_samples > 0 or floor > 0:
        inside = np.asarray(indices) < samples - end_zero_samples
        v = np.where(inside, np.maximum(v, floor), 0.0)
    if leader_floor > 0:
        v = np.maximum(v, leader_floor)
    return v


def reference_yaw_curvature(reference_yaw: np.ndarray, reference_speed: np.ndarray, dt: float) -> np.ndarray:
    """Curvature from consecutive reference headings (1/m) (``relax_curvature = "reference-yaw"``).

    ``(yaw_{k+1} - yaw_k) / (v_k dt + 1e-3)`` for ``k < T - 1`` and 0 at the
    last step (both scripts' ``linear_mpc_control``: ``kappa = dyaw / ds``
    with ``ds = xref[3, t] * DT + 1e-3``).
    """
    yaw = np.asarray(reference_yaw, dtype=float)
    v = np.asarray(reference_speed, dtype=float)
    kappa = np.zeros(yaw.size)
    kappa[:-1] = np.diff(yaw) / (v[:-1] * dt + 1e-3)
    return kappa
