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

from formation_mpc.core.jit import njit, njit_borrowing, njit_inline
from formation_mpc.core.model_kernels import euler_step


@njit_borrowing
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
        theta = state[i, 2]
        now = (state[i, 0], state[i, 1], theta, state[i, 3])
        nxt = euler_step(now, np.cos(theta), np.sin(theta), inputs, i, dt)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = nxt


@njit_inline
def measure_into(state: np.ndarray, rng: np.random.Generator, std: np.ndarray, out: np.ndarray) -> None:
    """``out`` = the true ``state`` (n, 4) plus measurement noise drawn from ``rng``: a standard
    normal per entry, row by row, times ``std`` (4,) of its component (m, m, rad, m/s); no draw when
    ``std`` is all zero. The compiled loop's draws; :meth:`~formation_mpc.sim.plant.Plant.measure`
    makes the same ones in numpy (bit for bit: ``tests/test_sim_kernels.py``), since handing the
    generator to compiled code costs about 5 us a call."""
    if not (std[0] != 0.0 or std[1] != 0.0 or std[2] != 0.0 or std[3] != 0.0):
        out[:] = state
        return
    for i in range(state.shape[0]):
        for c in range(4):
            out[i, c] = state[i, c] + rng.normal(0.0, 1.0) * std[c]


@njit_inline
def actuate_into(u: np.ndarray, rng: np.random.Generator, std: float, out: np.ndarray) -> None:
    """``out`` = the inputs ``u`` (n, 2) plus actuation noise of standard deviation ``std`` (m/s^2 and
    rad/s) drawn from ``rng``, row by row; no draw when ``std`` is 0. The compiled loop's draws;
    :meth:`Plant.advance` makes the same ones in numpy (as :func:`measure_into`)."""
    if std <= 0.0:
        out[:] = u
        return
    for i in range(u.shape[0]):
        for c in range(2):
            out[i, c] = u[i, c] + rng.normal(0.0, std)


@njit_borrowing
def braking_accel(v: float, a_max: float, dt: float) -> float:
    """The backup policy's acceleration at speed ``v`` (m/s): to rest in one step, at most ``a_max``."""
    return min(max(-v / dt, -a_max), a_max)


@njit_borrowing
def toward_zero(w: float, step: float) -> float:
    """``w`` moved toward 0 by ``step`` (rad/s), never past it."""
    if w > step:
        return w - step
    if w < -step:
        return w + step
    return 0.0


@njit
def braking_inputs(
    x: np.ndarray, u_prev: np.ndarray, a_max: float, domega_step: float, dt: float
) -> np.ndarray:
    """The backup policy's inputs (n, 2): brake at up to ``a_max``, yaw rate toward 0 by ``domega_step``.

    Parameters
    ----------
    x : ndarray, shape (n, 4)
        States ``[x, y, theta, v]``.
    u_prev : ndarray, shape (n, 2)
        Inputs applied the step before (the yaw-rate change is bounded from them).
    a_max : float
        Largest deceleration (m/s^2).
    domega_step : float
        Largest yaw-rate change in one step (rad/s).
    dt : float
        Step (s).
    """
    n = x.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0] = braking_accel(x[i, 3], a_max, dt)
        out[i, 1] = toward_zero(u_prev[i, 1], domega_step)
    return out


@njit_borrowing
def stop_fault_inputs(r: int, state: np.ndarray, applied: np.ndarray, u_prev: np.ndarray,
                      stopped: np.ndarray, fault: tuple) -> None:
    """Override robot ``r``'s row of ``applied`` (n, 2) in place (and zero its speed in ``state`` (n, 4)
    when it stops at once or has stopped).

    ``u_prev`` (n, 2) are the inputs taken the step before, ``stopped`` (n,) which robots have
    come to rest, ``fault = (stop_decel, domega_step, dt)`` (m/s^2, rad/s, s).
    """
    stop_decel, domega_step, dt = fault
    if stop_decel == 0.0 or stopped[r]:
        state[r, 3] = 0.0
        applied[r, 0] = 0.0
        applied[r, 1] = 0.0
    else:
        applied[r, 0] = braking_accel(state[r, 3], stop_decel, dt)
        applied[r, 1] = toward_zero(u_prev[r, 1], domega_step)


@njit_borrowing
def hold_stopped(r: int, before: np.ndarray, state: np.ndarray, stopped: np.ndarray) -> None:
    """After the plant's step: robot ``r`` at rest (or stopped before) stays where it was, speed 0.

    ``before`` (4,) is its state before the step, ``state`` (n, 4) the team's after it, ``stopped``
    (n,) which robots have come to rest (updated).
    """
    if stopped[r] or abs(state[r, 3]) < 1e-12:
        if stopped[r]:
            for c in range(4):
                state[r, c] = before[c]
        state[r, 3] = 0.0
        stopped[r] = True


@njit_borrowing
def delay_inputs(line: np.ndarray, at: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """The control delay's line of ``d`` steps: ``out`` gets the inputs (n, 2) put in ``d`` steps ago
    (zeros at first), ``u`` takes their place.

    ``line`` (d, n, 2) holds the inputs in flight and ``at`` (1,) the slot of the oldest; ``out`` and
    ``u`` are distinct arrays. A first-in, first-out queue of ``d`` entries, as a ring.
    """
    p = at[0]
    for i in range(u.shape[0]):
        for c in range(2):
            out[i, c] = line[p, i, c]
            line[p, i, c] = u[i, c]
    at[0] = (p + 1) % line.shape[0]


@njit_borrowing
def fuse_estimate(estimate: np.ndarray, held: np.ndarray, measured: np.ndarray, applied: np.ndarray,
                  fusion: tuple) -> None:
    """One update of :class:`~formation_mpc.sim.estimator.SafetyEstimator` in place.

    Parameters
    ----------
    estimate : ndarray, shape (n, 4)
        The estimates ``[x, y, theta, v]``, replaced by the new ones.
    held : ndarray of int, shape (1,)
        1 once ``estimate`` holds an estimate; at 0 the measurement is taken as it is.
    measured : ndarray, shape (n, 4)
        The new measurements.
    applied : ndarray, shape (n, 2)
        The inputs ``[a, omega]`` the robots applied since (m/s^2, rad/s).
    fusion : tuple
        ``(dt, gain (4,), limit (4,))``: the step (s), each component's gain, and
        the innovation beyond which a robot's estimate resets to its
        measurement (``gate`` measurement standard deviations; ``inf`` for a
        component measured without noise).

    The prediction is :func:`formation_mpc.world.model.step`
    (:func:`~formation_mpc.core.model_kernels.euler_step`, as :func:`team_step_states` takes it), the
    heading's innovation is wrapped
    as :func:`formation_mpc.world.model.wrap_angle` wraps it.
    """
    dt, gain, limit = fusion
    if held[0] == 0:
        for i in range(estimate.shape[0]):
            for c in range(4):
                estimate[i, c] = measured[i, c]
        held[0] = 1
        return
    two_pi = 2.0 * np.pi
    for i in range(estimate.shape[0]):
        theta = estimate[i, 2]
        now = (estimate[i, 0], estimate[i, 1], theta, estimate[i, 3])
        p0, p1, p2, p3 = euler_step(now, np.cos(theta), np.sin(theta), applied, i, dt)
        d0, d1, d3 = measured[i, 0] - p0, measured[i, 1] - p1, measured[i, 3] - p3
        d2 = (measured[i, 2] - p2 + np.pi) % two_pi - np.pi
        if abs(d0) > limit[0] or abs(d1) > limit[1] or abs(d2) > limit[2] or abs(d3) > limit[3]:
            for c in range(4):
                estimate[i, c] = measured[i, c]
            continue
        estimate[i, 0] = p0 + gain[0] * d0
        estimate[i, 1] = p1 + gain[1] * d1
        estimate[i, 2] = p2 + gain[2] * d2
        estimate[i, 3] = p3 + gain[3] * d3


@njit_borrowing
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


@njit_borrowing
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


@njit_borrowing
def expect_speeds(out: np.ndarray, measured: np.ndarray, applied: np.ndarray, dt: float) -> None:
    """``out[:] = measured[:, 3] + applied[:, 0] * dt``: each robot's own one-step speed prediction (m/s).

    ``measured`` (n, 4) the measured states, ``applied`` (n, 2) the inputs
    ``[a, omega]`` commanded, ``dt`` the step (s).
    """
    for i in range(out.shape[0]):
        out[i] = measured[i, 3] + applied[i, 0] * dt


@njit_borrowing
def add_gap(gaps: np.ndarray, row: int, expected: np.ndarray, measured: np.ndarray) -> None:
    """``gaps[row] = expected - measured[:, 3]``: the speed (m/s) each robot lost against its prediction."""
    for i in range(expected.shape[0]):
        gaps[row, i] = expected[i] - measured[i, 3]


@njit_borrowing
def watch_and_move(
    inputs: tuple, measured: np.ndarray, state: np.ndarray, dt: float, watch: tuple, book: np.ndarray,
    ends: np.ndarray,
) -> bool:
    """One step of the plant and the monitor, in place; False when a check may fire.

    What the loop does in numpy between the filter and the end checks, in the
    same order: the monitor adds the speed each robot lost against its last
    prediction (:func:`add_gap` of ``measured``, when it expects one), the
    team moves under the applied inputs (:func:`team_step_states`, ``state`` in place),
    the monitor records each robot's new prediction from the inputs taken
    (:func:`expect_speeds`), and the new states are scanned (:func:`team_scan`).

    Parameters
    ----------
    inputs : tuple
        ``(u, applied, hold)``: ``u`` and ``applied`` (n, 2) ``[a, omega]`` (m/s^2, rad/s) the
        inputs the robots commanded (the filter's) and those the actuators applied (``u`` plus
        actuation noise, the stopped robot's overridden); ``hold = (r, before (4,), stopped
        (n,))`` for :func:`hold_stopped` after the step (``r = -1``: no stopped robot).
    measured : ndarray, shape (n, 4)
        The states the controllers saw (the true states plus measurement noise).
    state : ndarray, shape (n, 4)
        True states, moved in place.
    dt : float
        Step (s).
    watch : tuple
        The monitor's ``(first, second, touch, nominal, gaps, expected)``:
        pairs, their contact and nominal distances (m), the window of speed
        lost (W, n) and the predicted speeds (n,) (m/s), both written.
    book : ndarray of int, shape (2,)
        The monitor's ``[steps observed, expecting]``, updated.
    ends : ndarray, shape (4,)
        ``[goal.stop_speed, faults.squeeze_clearance_m, faults.break_tolerance_m,
        faults.gap_speed_mps]`` (m/s, m, m, m/s).

    Returns
    -------
    bool
        True when the scan shows nothing the end checks act on: the fastest
        robot at or above the stop speed, no contact or squeeze (whether or
        not contacts end the run), no stretch or speed loss past its
        tolerance. False: the caller runs the end checks.
    """
    first, second, touch, nominal, gaps, expected = watch
    u, applied, hold = inputs
    if book[1]:
        add_gap(gaps, book[0] % gaps.shape[0], expected, measured)
        book[0] += 1
    team_step_states(state, applied, dt, state)
    if hold[0] >= 0:
        hold_stopped(hold[0], hold[1], state, hold[2])
    expect_speeds(expected, measured, u, dt)
    book[1] = 1
    _p, clear, _q, stretch, _r, lost, speed = team_scan(state, first, second, touch, nominal, gaps)
    if speed < ends[0] or clear < 0.0 or clear < ends[1]:
        return False
    if ends[2] > 0 and stretch > ends[2]:
        return False
    return not (ends[3] > 0 and book[0] > 0 and lost > ends[3])


@njit_borrowing
def record_step(
    k: int, row: tuple, log: tuple, u: np.ndarray, state: np.ndarray, progress: np.ndarray
) -> None:
    """Copy one step into the log's row ``k``: the plan, the inputs taken, the states after, the progress.

    ``row`` is ``(floats (P,), iterations (n,), fallbacks (n,))`` of the
    step's :class:`~formation_mpc.control.team.TeamPlan` (its float arrays
    laid out in one buffer), ``log`` is ``(rows (S + 1, P + 6 n), int_rows (S,
    2 n), fallbacks (S, n))`` of the :class:`~formation_mpc.sim.recorder.Recorder`:
    row ``k`` of ``rows`` takes the plan's floats then ``u`` (n, 2), row ``k +
    1`` the states (n, 4) after the step in its last ``4 n`` columns; row ``k``
    of ``int_rows`` the iterations then the ``progress``.
    """
    floats, iterations, fallbacks = row
    rows, int_rows, l_fallbacks = log
    n, size = state.shape[0], floats.shape[0]
    for c in range(size):
        rows[k, c] = floats[c]
    for i in range(n):
        for c in range(2):
            rows[k, size + 2 * i + c] = u[i, c]
        for c in range(4):
            rows[k + 1, size + 2 * n + 4 * i + c] = state[i, c]
        int_rows[k, i] = iterations[i]
        int_rows[k, n + i] = progress[i]
        l_fallbacks[k, i] = fallbacks[i]


@njit_borrowing
def plain_step(k: int, inputs: tuple, measured: np.ndarray, state: np.ndarray, progress: np.ndarray,
               dt: float, monitor: tuple, ends: np.ndarray, row: tuple, log: tuple) -> bool:
    """:func:`watch_and_move` then :func:`record_step` of row ``k``, in one call; the former's answer.

    ``inputs = (u, taken, applied, hold)``: ``(u, applied, hold)`` and ``monitor = (watch, book)``
    are :func:`watch_and_move`'s; the log keeps ``taken`` (n, 2), the inputs the plant took
    (``u`` but for a stopped robot's).
    """
    quiet = watch_and_move((inputs[0], inputs[2], inputs[3]), measured, state, dt, monitor[0], monitor[1],
                           ends)
    record_step(k, row, log, inputs[1], state, progress)
    return quiet
