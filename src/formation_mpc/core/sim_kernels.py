"""Compiled kernels of the simulation loop: the plant's step and the monitor's per-step scan.

Each step of a run moves the team once and scans it once; in numpy these are a
dozen small array operations (several microseconds each for a team of four),
compiled they are one call each. :func:`team_step_states` is
:func:`formation_mpc.world.model.step` over a team, :func:`team_scan` is what
:class:`~formation_mpc.sim.monitor.TeamMonitor` reads off the states (closest
and most stretched pair, the largest speed lost), :func:`all_slower` the
loop's "is everybody (nearly) at rest" test. The readable numpy versions are
the reference: ``tests/test_sim_kernels.py`` checks the kernels against them
bit for bit.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit


@njit
def team_step_states(state: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """The team's states after one forward-Euler step (eqs. 4-7), as a new array.

    Parameters
    ----------
    state : ndarray, shape (n, 4)
        States ``[x, y, theta, v]`` (m, m, rad, m/s).
    inputs : ndarray, shape (n, 2)
        Inputs ``[a, omega]`` (m/s^2, rad/s).
    dt : float
        Step length (s).

    Returns
    -------
    ndarray, shape (n, 4)
        :func:`formation_mpc.world.model.step` ``(state, inputs, dt)``.
    """
    out = np.empty(state.shape)
    for i in range(state.shape[0]):
        theta, v = state[i, 2], state[i, 3]
        out[i, 0] = state[i, 0] + v * np.cos(theta) * dt
        out[i, 1] = state[i, 1] + v * np.sin(theta) * dt
        out[i, 2] = theta + inputs[i, 1] * dt
        out[i, 3] = v + inputs[i, 0] * dt
    return out


@njit
def all_slower(state: np.ndarray, speed: float) -> bool:
    """True when every robot's ``|v|`` (``state[:, 3]``, m/s) is below ``speed`` (m/s)."""
    for i in range(state.shape[0]):
        if not abs(state[i, 3]) < speed:
            return False
    return True


@njit
def team_scan(state: np.ndarray, pairs: tuple, gaps: np.ndarray) -> tuple:
    """The monitor's view of ``state`` (n, 4): the closest and most stretched pair, the most speed lost.

    Parameters
    ----------
    state : ndarray, shape (n, 4)
        True states (m, m, rad, m/s).
    pairs : tuple
        ``(first, second, touch, nominal)``: the pairs ``(first[p], second[p])``
        (int arrays), their contact distances and nominal distances (m).
    gaps : ndarray, shape (W, n)
        Speed lost per step over the window (m/s).

    Returns
    -------
    tuple
        ``(p_clear, clearance, p_stretch, stretch, robot, lost)``: the pair of
        least centre distance less ``touch`` and that clearance (m), the pair of
        largest distance less ``nominal`` and that stretch (m) (the first such
        pair on ties), and the robot of the largest window sum of ``gaps`` with
        that sum (m/s), the first such robot on ties.
    """
    first, second, touch, nominal = pairs
    p_clear, p_stretch = 0, 0
    clear, stretch = np.inf, -np.inf
    for p in range(first.shape[0]):
        i, j = first[p], second[p]
        d = np.hypot(state[i, 0] - state[j, 0], state[i, 1] - state[j, 1])
        if d - touch[p] < clear:
            clear, p_clear = d - touch[p], p
        if d - nominal[p] > stretch:
            stretch, p_stretch = d - nominal[p], p
    robot, lost = 0, -np.inf
    for r in range(gaps.shape[1]):
        total = 0.0
        for w in range(gaps.shape[0]):
            total += gaps[w, r]
        if total > lost:
            robot, lost = r, total
    return p_clear, clear, p_stretch, stretch, robot, lost
