"""The steps of a plain run in one compiled call: plan, screen, move, check and log, step after step.

A plain run (:meth:`formation_mpc.sim.simulation.Simulation._plain_step_data`:
no user input filter; noise, the ``[estimator]``, control delay and a stopped
robot are fine) on the compiled core needs Python only when the team monitor, the goal
check or a contact asks for a decision after a step. :func:`run_steps` runs
the steps in between in one call, each exactly as the step-by-step loop
(:meth:`Simulation._advance`) runs it, from the same compiled pieces:

1. the measured states are the true ones plus measurement noise, drawn from
   the run's generator as :meth:`Plant.measure` draws it (numba's
   ``Generator.normal`` gives numpy's numbers and advances the same state), and with the
   ``[estimator]`` on, what the team sees is the filter's estimate after this measurement
   (:func:`~formation_mpc.core.ekf_kernel.ekf_correct`, on :class:`~formation_mpc.sim.ekf.Ekf`'s arrays);
2. the team plans (:func:`~formation_mpc.control.team_step.team_step`) into the
   recorder's plan buffer, and :func:`~formation_mpc.core.sim_kernels.plan_totals`
   shares the team step's time among the robots;
3. the control delay holds the plan back (:func:`~formation_mpc.core.sim_kernels.delay_inputs`,
   the plant's own line), and the safety filter (:meth:`SafetyFilter.apply`'s compiled parts)
   on the safety layer's
   estimate (:func:`~formation_mpc.core.sim_kernels.fuse_estimate`; the measurement
   itself without noise): its screen (:func:`~formation_mpc.sim.safety_filter.screen`)
   tests the planned inputs and, when they fail it,
   :func:`~formation_mpc.sim.safety_filter.resolve_inputs` makes them safe;
4. actuation noise is added to the filter's inputs (as :meth:`Plant.advance` adds it), a
   stopped robot's are overridden (:func:`~formation_mpc.core.sim_kernels.stop_fault_inputs`),
   and :func:`~formation_mpc.core.sim_kernels.plain_step` moves the plant under them (holding
   a stopped robot at rest), keeps the monitor's books and writes the log's row (the inputs
   the plant took); the ``[estimator]`` predicts with those inputs
   (:func:`~formation_mpc.core.ekf_kernel.ekf_predict`); when the step reports something to decide,
   the call returns after it.

Each step is timed on the clock of ``time.perf_counter``
(:func:`~formation_mpc.core.clock.now_s`) and what Python keeps per step (the
step's time, the team step's time and QP counts, the filter's time, margin and
infeasible flag) is written into ``records``; :meth:`Simulation._advance_compiled` hands them on
to the recorder and the safety layer.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.hybrid import curvature_ahead, step_mode
from formation_mpc.control.team_step import team_step
from formation_mpc.core.clock import now_s
from formation_mpc.core.ekf_kernel import ekf_correct, ekf_predict
from formation_mpc.core.jit import njit
from formation_mpc.core.sim_kernels import (
    actuate_into,
    delay_inputs,
    fuse_estimate,
    measure_into,
    plain_step,
    plan_totals,
    stop_fault_inputs,
)
from formation_mpc.sim.safety_filter import resolve_inputs, screen


@njit
def run_steps(first: int, last: int, plan: tuple, safety: tuple, plant: tuple, records: tuple,
              rng: np.random.Generator) -> tuple:
    """Run steps ``first`` to at most ``last - 1``; the index of the step after the last one run, and
    whether that step left something to decide.

    The call stops early after a step with something to decide (the
    monitor's or the goal check's: :func:`plain_step` returned False), and before
    a step whose hybrid mode or blend would change (then that step is not run).

    Parameters
    ----------
    first, last : int
        Step indices: the call runs ``first, first + 1, ...`` and stops before ``last``.
    plan : tuple
        :func:`team_step`'s six arguments (:meth:`TeamCore.arguments`), whose
        ``team[0]`` (measured states, n x 4) and ``team[1]`` (last inputs, n x 2)
        are this loop's buffers, ``(fallbacks (n,), step_times_s (n,))`` of
        the plan buffer that ``plan_totals`` writes, and ``hybrid = (on, state (4,),
        candidate (4,), curvature (N,), front (F,), ahead, params (4,))``: whether the
        strategy is hybrid (1), its mode (:func:`~formation_mpc.control.hybrid.step_mode`'s
        state, after step ``first``'s update, which the caller makes), a buffer, the
        centerline's curvature (1/m), the front row's robots, the look-ahead (samples) and
        :func:`~formation_mpc.control.hybrid.mode_params`. From the second step on, the
        mode steps here; a step whose mode or blend would change is not run: the call
        returns before it (the caller updates the mode and the team's graph and calls again).
    safety : tuple
        ``(on, (geo, fixed_pairs, raw), (sqp_iterations, bisections), floor, estimation)``
        of the run's filter (:meth:`SafetyLayer.filter_arguments`; never read
        when ``on`` is False).
    plant : tuple
        ``(dt, monitor, ends, row, log, state, noise, fault, estimator)``: :func:`plain_step`'s arguments,
        the true states (n, 4), advanced in place, and ``noise = (measurement std (4,),
        actuation std, applied (n, 2), line (d, n, 2), at (1,), delayed (n, 2))``:
        :attr:`Plant.noise_arrays`, the applied inputs' buffer, the
        control delay's line (:attr:`Plant.delay_line`, ``d = 0`` without delay) and the
        delayed inputs' buffer; then ``fault = (step, robot, stopped (n,), params, taken (n, 2),
        before (4,))``: the first step index of the stopped-robot fault and its robot (-1: none),
        :meth:`SafetyLayer.stop_fault_data`, and buffers for the inputs taken and the robot's
        state before the step; ``estimator = (on, x, P, held, params, R, scratch)``: whether the
        ``[estimator]`` is on (1) and its arrays (:meth:`Ekf.arrays`, zero-sized when off).
    records : tuple
        Per-step arrays (one entry per step index), written for the steps run:
        ``(step_s, team_s, qps, failed, filter_s, margin, infeasible, clock, asked)``:
        the step's time and the team step's (s), QPs solved and failed, the
        filter's time (s), margin (m) and infeasible flag, the clock's buffer, and the
        inputs asked of the filter (the plan, or the delayed plan; (S, n, 2)).
    rng : numpy.random.Generator
        The run's generator, which the noise is drawn from. An argument of its own: numba
        types a tuple holding a generator in Python, about 200 us a call, and one of arrays
        in C.
    """
    args, totals, hybrid = plan
    mode_on, mode_state, candidate, curvature, front, ahead, mode_params = hybrid
    # the team step's arguments taken from their tuple once: taking them at each step would count a
    # reference to each of their arrays, each time (atomic operations, a tenth of a step)
    static, couplings, team, shared, out, qp = args
    measured, u_prev, nearest = team[0], team[1], team[2]
    planned, iterations, failures, fallback = out[0], out[3], out[4], out[5]
    on, filt, limits, floor, estimation = safety
    geo, fixed = filt[0], filt[1]
    exact, estimate, held, fusion = estimation
    dt, monitor, ends, row, log, state, noise, fault, estimator = plant
    ekf_on, ekf_x, ekf_P, ekf_held, ekf_params, ekf_R, ekf_scratch = estimator
    measure_std, actuation_std, applied, line, line_at, delayed = noise
    fault_step, fault_robot, stopped, fault_params, taken_buffer, before = fault
    step_s, team_s, qps, failed, filter_s, margin, infeasible, clock, asked = records
    n = state.shape[0]
    for k in range(first, last):
        start = now_s(clock)
        if mode_on and k > first:  # the hybrid mode moves on: the loop goes on while it holds
            index = 0
            for f in front:
                index = max(index, nearest[f])
            candidate[:] = mode_state
            step_mode(candidate, curvature_ahead(curvature, index, ahead), mode_params, dt)
            if candidate[0] != mode_state[0] or candidate[1] != mode_state[1]:
                return k, False
            mode_state[:] = candidate
        measure_into(state, rng, measure_std, measured)
        if ekf_on:  # the team sees the filter's estimate
            ekf_correct(ekf_x, ekf_P, ekf_held, measured, ekf_R, ekf_scratch)
            measured[:] = ekf_x
        team_step(static, couplings, team, shared, out, qp)
        planned_at = now_s(clock)
        elapsed = planned_at - start
        qps[k], failed[k] = plan_totals((iterations, failures, fallback, totals[0], totals[1]),
                                        elapsed / max(n, 1))
        team_s[k] = elapsed
        u = planned
        if line.shape[0]:  # the control delay: the plan of d steps ago goes on
            delay_inputs(line, line_at, planned, delayed)
            u = delayed
        for i in range(n):
            asked[k, i, 0], asked[k, i, 1] = u[i, 0], u[i, 1]
        if on:
            seen = measured
            if not exact:  # the filter acts on the safety layer's estimate
                fuse_estimate(estimate, held, measured, u_prev, fusion)
                seen = estimate
            h = screen(seen, u, u_prev, geo, fixed, floor)
            infeasible[k] = False
            if h < 0.0:
                u, h, doomed = resolve_inputs(seen, u.copy(), u_prev, filt, limits, floor)
                infeasible[k] = doomed
            filter_s[k], margin[k] = now_s(clock) - planned_at, h
        actuate_into(u, rng, actuation_std, applied)
        taken = u
        holding = -1
        if fault_robot >= 0 and k >= fault_step:  # the stopped robot's inputs, as the plant overrides them
            r = fault_robot
            stop_fault_inputs(r, state, applied, u_prev, stopped, fault_params)
            for i in range(n):
                taken_buffer[i, 0], taken_buffer[i, 1] = u[i, 0], u[i, 1]
            taken_buffer[r, 0], taken_buffer[r, 1] = applied[r, 0], applied[r, 1]
            for c in range(4):
                before[c] = state[r, c]
            taken = taken_buffer
            holding = r
        quiet = plain_step(k, (u, taken, applied, (holding, before, stopped)), measured, state, nearest, dt,
                           monitor, ends, row, log)
        u_prev[:] = taken
        if ekf_on:  # odometry: the inputs the plant took
            ekf_predict(ekf_x, ekf_P, taken, ekf_params, ekf_scratch)
        step_s[k] = now_s(clock) - start
        if not quiet:
            return k + 1, True
    return last, False


def step_records(rows: int, n: int) -> tuple:
    """Zeroed ``records`` of :func:`run_steps` for ``rows`` step indices and ``n`` robots."""
    from formation_mpc.core.clock import clock_buffer

    return (np.zeros(rows), np.zeros(rows), np.zeros(rows, dtype=np.int64), np.zeros(rows, dtype=np.int64),
            np.zeros(rows), np.zeros(rows), np.zeros(rows, dtype=np.bool_), clock_buffer(),
            np.zeros((rows, n, 2)))
