"""What an agent on one robot sees and earns: pure numpy on the team's states.

Observation of robot ``i`` (float32, length ``8 + 2 (n - 1)``; m, rad, m/s):

==========  ==================================================================
index       meaning
==========  ==================================================================
0           lateral error: signed distance from the robot's own path at its
            nearest sample, left of the path positive (m)
1           heading error: ``theta`` minus the path's heading there, wrapped
            to [-pi, pi) (rad)
2           speed ``v`` (m/s)
3           reference speed: the speed profile at that sample (m/s)
4           curvature of the robot's own path there (1/m, left positive)
5           progress: arc length of that sample over the path's length (0 to 1)
6, 7        the input applied at the previous step, ``a`` (m/s^2), ``omega``
            (rad/s)
8 + 2m, +1  for each other robot ``j`` in increasing index order: its
            formation error seen from robot ``i``, in the path frame (along,
            lateral): ``R(-psi) (p_j - p_i) - (o_j - o_i)`` with ``psi`` the
            centreline heading at robot ``i``'s sample and ``o`` the nominal
            offsets (m); zero when the pair sits exactly in formation
==========  ==================================================================

Action of a robot: ``[a, omega]``, acceleration (m/s^2) and yaw rate (rad/s),
within ``[-limits.a_max, limits.a_max] x [-limits.omega_max, limits.omega_max]``;
the simulation also limits the yaw-rate change per step (``limits.domega_max``).

Reward of robot ``i`` for one step ``dt``::

    r_i = progress_i - dt * (w_lateral * e_lat_i**2
                             + w_formation * sum over i's side pairs (||p_i - p_j|| - d_ij)**2
                             + w_input * (a_i**2 + omega_i**2))
          - contact_penalty * [robot i's footprint touches another's: ||p_i - p_j|| < r_i + r_j]

``progress_i`` is the arc length (m) its nearest path sample advanced this step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_mpc.control.reference import progress_index


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the per-robot reward (see the module docstring).

    Attributes
    ----------
    lateral : float
        On the squared lateral error (1/(m s)) (10).
    formation : float
        On each squared side-pair deviation (1/(m s)) (100).
    input : float
        On ``a**2 + omega**2`` (1) (0.01).
    contact_penalty : float
        Taken once per step in which the robot's footprint overlaps another's (10).
    """

    lateral: float = 10.0
    formation: float = 100.0
    input: float = 0.01
    contact_penalty: float = 10.0


def observation_size(n_robots: int) -> int:
    """Length of one robot's observation vector in a team of ``n_robots``."""
    return 8 + 2 * (n_robots - 1)


def advance_nearest(scenario: Any, states: np.ndarray, nearest: np.ndarray) -> np.ndarray:
    """Each robot's nearest sample of its own path, searched forward from ``nearest``."""
    window = scenario.settings.path.search_window
    return np.array([
        progress_index(track, states[i, :2], int(nearest[i]), window)
        for i, track in enumerate(scenario.tracks)
    ], dtype=int)


def lateral_error(path: Any, k: int, xy: np.ndarray) -> float:
    """Signed distance (m) of ``xy`` from sample ``k`` of ``path``, across its tangent (left positive)."""
    yaw = float(path.yaw[k])
    return float(-np.sin(yaw) * (xy[0] - path.x[k]) + np.cos(yaw) * (xy[1] - path.y[k]))


def robot_observation(
    scenario: Any, states: np.ndarray, u_prev: np.ndarray, nearest: np.ndarray, i: int
) -> np.ndarray:
    """Robot ``i``'s observation (see the module docstring) from true states (n, 4)."""
    track = scenario.tracks[i]
    path = track.path
    k = int(nearest[i])
    theta, v = states[i, 2], states[i, 3]
    lateral = lateral_error(path, k, states[i, :2])
    heading = (theta - float(path.yaw[k]) + np.pi) % (2.0 * np.pi) - np.pi
    psi = float(track.center_yaw[k])
    c, s = np.cos(psi), np.sin(psi)
    offsets = scenario.formation.offsets
    errors = []
    for j in range(states.shape[0]):
        if j == i:
            continue
        gx, gy = states[j, :2] - states[i, :2]
        along, side = c * gx + s * gy, -s * gx + c * gy
        errors += [along - (offsets[j, 0] - offsets[i, 0]), side - (offsets[j, 1] - offsets[i, 1])]
    length = max(float(path.s[-1]), 1e-9)
    head = [lateral, heading, v, track.speed[k], path.curvature[k], path.s[k] / length, *u_prev[i]]
    return np.asarray(head + errors, dtype=np.float32)


def robot_rewards(
    scenario: Any,
    states: np.ndarray,
    inputs: np.ndarray,
    nearest_before: np.ndarray,
    nearest_after: np.ndarray,
    weights: RewardWeights,
) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's reward for the step that led to ``states`` (n, 4), and who touches whom.

    Returns
    -------
    rewards : ndarray, shape (n,)
    contact : ndarray of bool, shape (n,)
        True for a robot whose footprint overlaps another's.
    """
    dt = scenario.settings.mpc.dt
    n = states.shape[0]
    rewards = np.zeros(n)
    for i, track in enumerate(scenario.tracks):
        a, b = int(nearest_before[i]), int(nearest_after[i])
        progress = float(track.path.s[b] - track.path.s[a])
        lateral = lateral_error(track.path, b, states[i, :2])
        effort = float(inputs[i] @ inputs[i])
        rewards[i] = progress - dt * (weights.lateral * lateral**2 + weights.input * effort)
    for i, j in scenario.formation.side_pairs:
        dev = float(np.hypot(*(states[i, :2] - states[j, :2]))) - scenario.formation.nominal_distance(i, j)
        rewards[i] -= dt * weights.formation * dev**2
        rewards[j] -= dt * weights.formation * dev**2
    from formation_mpc.world.bodies import body_radii

    radii = body_radii(scenario.formation, scenario.settings.robot.radius_m)
    gaps = np.hypot(*(states[:, None, :2] - states[None, :, :2]).transpose(2, 0, 1)) - radii[:, None] - radii
    np.fill_diagonal(gaps, np.inf)
    contact = np.min(gaps, axis=1) < 0.0
    rewards[contact] -= weights.contact_penalty
    return rewards, contact
