"""Compiled kernels of the simulation loop: the plant's step and the monitor's per-step scan.

Each step of a run moves the team once and scans it once; in numpy these are a
dozen small array operations (several microseconds each for a team of four),
compiled they are one call each. :func:`team_step_states` is
:func:`formation_mpc.world.model.step` over a team, :func:`team_scan` is what
:class:`~formation_mpc.sim.monitor.TeamMonitor` and the loop's end checks read
off the states (closest and most stretched pair, the largest speed lost, the
fastest robot), :func:`plan_totals`, :func:`expect_speeds` and :func:`add_gap` the small
sums and differences of the team's plan and of the monitor's speed
bookkeeping. The
readable numpy versions are
the reference: ``tests/test_sim_kernels.py`` checks the kernels against them
bit for bit.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit


@njit
def team_step_states(state: np.ndarray, inputs: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Write the team's states after one forward-Euler step (eqs. 4-7) into ``out`` (n, 4).

    Parameters
    ----------
    state : ndarray, shape (n, 4)
        States ``[x, y, theta, v]`` (m, m, rad, m/s).
    inputs : ndarray, shape (n, 2)
        Inputs ``[a, omega]`` (m/s^2, rad/s).
    dt : float
        Step length (s).
    out : ndarray, shape (n, 4)
        Written: :func:`formation_mpc.world.model.step` ``(state, inputs, dt)``
        (``out`` may be ``state`` itself).
    """
    for i in range(state.shape[0]):
        theta, v = state[i, 2], state[i, 3]
        out[i, 0] = state[i, 0] + v * np.cos(theta) * dt
        out[i, 1] = state[i, 1] + v * np.sin(theta) * dt
        out[i, 2] = theta + inputs[i, 1] * dt
        out[i, 3] = v + inputs[i, 0] * dt


@njit
def team_scan(
    state: np.ndarray, first: np.ndarray, second: np.ndarray, touch: np.ndarray, nominal: np.ndarray,
    gaps: np.ndarray,
) -> tuple:
    """The monitor's view of ``state`` (n, 4): the closest and most stretched pair, the most speed lost.

    Parameters
    ----------
    state : ndarray, shape (n, 4)
        True states (m, m, rad, m/s).
    first, second : ndarray of int, shape (P,)
        The pairs ``(first[p], second[p])``.
    touch, nominal : ndarray, shape (P,)
        Their contact distances and nominal distances (m).
    gaps : ndarray, shape (W, n)
        Speed lost per step over the window (m/s).

    Returns
    -------
    tuple
        ``(p_clear, clearance, p_stretch, stretch, robot, lost, speed)``: the
        pair of least centre distance less ``touch`` and that clearance (m),
        the pair of largest distance less ``nominal`` and that stretch (m) (the
        first such pair on ties), the robot of the largest window sum of
        ``gaps`` with that sum (m/s), the first such robot on ties, and the
        largest ``|v|`` of the team (m/s; ``inf`` when a speed is NaN, so that
        ``speed < s`` is exactly "every ``|v| < s``").
    """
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
    speed = 0.0
    for i in range(state.shape[0]):
        v = abs(state[i, 3])
        if np.isnan(v):
            speed = np.inf
            break
        speed = max(speed, v)
    return p_clear, clear, p_stretch, stretch, robot, lost, speed


@njit
def plan_totals(plan: tuple, step_time_s: float) -> tuple:
    """Finish one team step's plan in place; its totals ``(iterations.sum(), failures.sum())``.

    Parameters
    ----------
    plan : tuple
        ``(iterations, failures, fallback, fallbacks, step_times_s)``, each of
        shape (n,): QP solves, failed solves and fallback kind (0 none) of
        every robot (int), and, written, ``fallbacks = fallback > 0`` (bool)
        and every robot's share of the step's time (s).
    step_time_s : float
        That share (s).
    """
    iterations, failures, fallback, fallbacks, step_times = plan
    total, failed = 0, 0
    for i in range(iterations.shape[0]):
        total += iterations[i]
        failed += failures[i]
        fallbacks[i] = fallback[i] > 0
        step_times[i] = step_time_s
    return total, failed


@njit
def expect_speeds(out: np.ndarray, measured: np.ndarray, applied: np.ndarray, dt: float) -> None:
    """``out[:] = measured[:, 3] + applied[:, 0] * dt``: each robot's own one-step speed prediction (m/s).

    ``measured`` (n, 4) the measured states, ``applied`` (n, 2) the inputs
    ``[a, omega]`` commanded, ``dt`` the step (s).
    """
    for i in range(out.shape[0]):
        out[i] = measured[i, 3] + applied[i, 0] * dt


@njit
def add_gap(gaps: np.ndarray, row: int, expected: np.ndarray, measured: np.ndarray) -> None:
    """``gaps[row] = expected - measured[:, 3]``: the speed (m/s) each robot lost against its prediction."""
    for i in range(expected.shape[0]):
        gaps[row, i] = expected[i] - measured[i, 3]
