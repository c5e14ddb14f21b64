"""The simulation loop's compiled kernels against the readable numpy they replace, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.core.sim_kernels import (
    add_gap,
    expect_speeds,
    plan_totals,
    team_scan,
    team_step_states,
)
from formation_mpc.world.model import step

RNG = np.random.default_rng(20261215)


def _states(n: int) -> np.ndarray:
    return RNG.normal(size=(n, 4)) * np.array([5.0, 5.0, 8.0, 1.5])


@pytest.mark.parametrize("n", [1, 4, 33])
def test_the_plant_step_is_the_models_step_bit_for_bit(n: int) -> None:
    for _ in range(50):
        state, inputs = _states(n), RNG.normal(size=(n, 2))
        out = np.full((n, 4), np.nan)
        team_step_states(state, inputs, 0.05, out)
        assert np.array_equal(out, step(state, inputs, 0.05))
        in_place = state.copy()
        team_step_states(in_place, inputs, 0.05, in_place)
        assert np.array_equal(in_place, out)


def _scan_numpy(state, first, second, touch, nominal, gaps):
    """The monitor's checks as they read in numpy: argmin/argmax take the first on ties."""
    d = np.hypot(state[first, 0] - state[second, 0], state[first, 1] - state[second, 1])
    clear, stretch = d - touch, d - nominal
    lost = gaps.sum(axis=0)
    p, q, r = int(np.argmin(clear)), int(np.argmax(stretch)), int(np.argmax(lost))
    return p, clear[p], q, stretch[q], r, lost[r], float(np.max(np.abs(state[:, 3])))


@pytest.mark.parametrize("n", [2, 4, 9])
def test_the_team_scan_is_numpys_argmin_argmax_and_sum(n: int) -> None:
    first, second = (a.astype(int) for a in np.triu_indices(n, 1))
    for _ in range(50):
        state = _states(n)
        touch = RNG.uniform(0.5, 1.0, first.size)
        nominal = RNG.uniform(1.0, 3.0, first.size)
        gaps = RNG.normal(size=(int(RNG.integers(1, 12)), n)) * 0.1
        got = team_scan(state, first, second, touch, nominal, gaps)
        assert tuple(got) == _scan_numpy(state, first, second, touch, nominal, gaps)


def test_the_scan_takes_the_first_pair_and_robot_on_ties_and_a_nan_speed_as_moving() -> None:
    state = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]])
    first, second = np.array([0, 1, 0]), np.array([1, 2, 2])
    got = team_scan(state, first, second, np.full(3, 0.5), np.array([2.0, 2.0, 3.0]), np.zeros((3, 3)))
    assert (got[0], got[2], got[4]) == (0, 0, 0)
    state[1, 3] = np.nan
    assert team_scan(state, first, second, np.ones(3), np.ones(3), np.zeros((1, 3)))[6] == np.inf


def test_the_monitor_bookkeeping_is_numpys() -> None:
    measured, applied = _states(5), RNG.normal(size=(5, 2))
    expected = np.empty(5)
    expect_speeds(expected, measured, applied, 0.05)
    assert np.array_equal(expected, measured[:, 3] + applied[:, 0] * 0.05)
    gaps = np.zeros((3, 5))
    later = _states(5)
    add_gap(gaps, 2, expected, later)
    assert np.array_equal(gaps[2], expected - later[:, 3])
    assert not gaps[:2].any()


def test_the_plan_totals_are_numpys_sums() -> None:
    iterations = RNG.integers(0, 6, 7)
    failures = RNG.integers(0, 3, 7)
    fallback = RNG.integers(0, 3, 7)
    fallbacks = np.zeros(7, dtype=bool)
    times = np.zeros(7)
    got = plan_totals((iterations, failures, fallback, fallbacks, times), 2.5e-5)
    assert got == (iterations.sum(), failures.sum())
    assert np.array_equal(fallbacks, fallback > 0)
    assert np.all(times == 2.5e-5)


@pytest.mark.parametrize("rows, cols, spacing", [(2, 2, 0.5), (3, 2, 0.5), (7, 5, 0.37)])
def test_the_monitor_watches_the_formations_pairs_at_their_nominal_distances(rows, cols, spacing) -> None:
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.monitor import TeamMonitor
    from formation_mpc.world.bodies import contact_distances
    from formation_mpc.world.formation import grid_formation

    s = resolve_settings("dual", None, [])
    formation = grid_formation(rows, cols, spacing)
    radii = np.linspace(0.1, 0.2, formation.size)
    monitor = TeamMonitor(formation, radii, s.faults, s.mpc.dt)
    pairs = formation.all_pairs
    assert monitor.pairs == pairs
    assert np.array_equal(monitor.nominal, [formation.nominal_distance(i, j) for i, j in pairs])
    assert np.array_equal(monitor.touch, [contact_distances(radii)[i, j] for i, j in pairs])


def _monitor_and_ends(n: int, count: int, expecting: bool):
    first, second = (a.astype(np.int64) for a in np.triu_indices(n, 1))
    touch = RNG.uniform(0.01, 0.1, first.size)
    nominal = RNG.uniform(0.5, 3.0, first.size)
    gaps = RNG.normal(size=(4, n)) * 0.05
    expected = RNG.normal(size=n)
    book = np.array([count, int(expecting)], dtype=np.int64)
    on = RNG.uniform(size=2) < 0.5  # the stretch and speed-loss checks, each on or off (0)
    ends = np.array([RNG.uniform(0, 0.5), RNG.uniform(-1, 0.1), on[0] * RNG.uniform(0, 2.0),
                     on[1] * RNG.uniform(0, 0.3)])
    return (first, second, touch, nominal, gaps, expected), book, ends


def _plain_numpy(u, measured, state, dt, watch, book, ends):
    """The loop's plain step as the monitor and plant do it in numpy, and the end checks' quiet test."""
    first, second, touch, nominal, gaps, expected = watch
    if book[1]:
        gaps[book[0] % gaps.shape[0]] = expected - measured[:, 3]
        book[0] += 1
    state[:] = step(state, u, dt)
    expected[:] = measured[:, 3] + u[:, 0] * dt
    book[1] = 1
    _p, clear, _q, stretch, _r, lost, speed = _scan_numpy(state, first, second, touch, nominal, gaps)
    events = (speed < ends[0], clear < 0.0, clear < ends[1], ends[2] > 0 and stretch > ends[2],
              ends[3] > 0 and book[0] > 0 and lost > ends[3])
    return not any(events)


LOGGED = ("planned", "references", "predictions", "step_times_s", "iterations", "fallbacks", "inputs",
          "states", "progress")


@pytest.mark.parametrize("n", [2, 4, 9])
def test_the_plain_step_is_the_monitor_and_plant_in_numpy_and_writes_the_log_row(n: int) -> None:
    from formation_mpc.core.sim_kernels import plain_step
    from formation_mpc.sim.recorder import Recorder

    horizon, steps = 6, 5
    quiet_seen = set()
    for trial in range(200):
        u, measured = RNG.normal(size=(n, 2)), _states(n)
        state = measured + (RNG.normal(size=(n, 4)) * 1e-3 if trial % 2 else 0.0)
        watch, book, ends = _monitor_and_ends(n, int(RNG.integers(0, 9)), bool(trial % 3))
        ref_watch = tuple(a.copy() for a in watch)
        ref_state, ref_book = state.copy(), book.copy()
        want = _plain_numpy(u, measured, ref_state, 0.05, ref_watch, ref_book, ends)
        recorder = Recorder(steps, RNG.normal(size=(n, 4)), horizon)
        plan = recorder.next_plan()
        for a in (plan.inputs, plan.references, plan.predictions, plan.step_times_s):
            a[...] = RNG.normal(size=a.shape)
        plan.iterations[:] = RNG.integers(0, 5, n)
        plan.fallbacks[:] = RNG.uniform(size=n) > 0.5
        progress = RNG.integers(0, 500, n)
        k = int(RNG.integers(0, steps))
        before = {name: getattr(recorder, name).copy() for name in LOGGED}
        no_hold = (-1, np.zeros(4), np.zeros(n, dtype=np.bool_))
        got = plain_step(k, (u, u, u, no_hold), measured, state, progress, 0.05, (watch, book), ends,
                         recorder.row_arrays, recorder.log_arrays)
        assert got == want
        quiet_seen.add(got)
        assert np.array_equal(state, ref_state) and np.array_equal(book, ref_book)
        for a, b in zip(watch, ref_watch, strict=True):
            assert np.array_equal(a, b)
        wrote = {"planned": plan.inputs, "references": plan.references, "predictions": plan.predictions,
                 "step_times_s": plan.step_times_s, "iterations": plan.iterations,
                 "fallbacks": plan.fallbacks, "inputs": u, "progress": progress}
        for name in LOGGED:  # the step's row and nothing else
            now, was = getattr(recorder, name), before[name]
            row = k + 1 if name == "states" else k
            assert np.array_equal(now[row], state if name == "states" else wrote[name])
            assert np.array_equal(np.delete(now, row, axis=0), np.delete(was, row, axis=0), equal_nan=True)
    assert quiet_seen == {True, False}  # both answers were exercised


def _fused_numpy(estimate, measured, applied, dt, gain, std, gate):
    """The safety estimator's update as it read in numpy: predict with the model, correct, gate."""
    from formation_mpc.world.model import wrap_angle

    predicted = step(estimate, applied, dt)
    innovation = measured - predicted
    innovation[:, 2] = wrap_angle(innovation[:, 2])
    scale = np.where(std > 0, std, np.inf)
    jumped = np.any(np.abs(innovation) > gate * scale, axis=1)
    out = predicted + gain * innovation
    out[jumped] = measured[jumped]
    return out, jumped


@pytest.mark.parametrize("n", [1, 4, 17])
def test_the_safety_estimate_is_the_numpy_fusion_bit_for_bit(n: int) -> None:
    from formation_mpc.core.sim_kernels import fuse_estimate

    dt, gate = 0.05, 5.0
    jumps = set()
    for _ in range(300):
        std = np.abs(RNG.normal(size=4)) * 0.02 * (RNG.uniform(size=4) > 0.2)  # some components exact
        gain = np.where(std > 0, RNG.uniform(0.05, 1.0, 4), 1.0)
        estimate = _states(n)
        applied = RNG.normal(size=(n, 2))
        predicted = step(estimate, applied, dt)
        measured = predicted + RNG.normal(size=(n, 4)) * std * RNG.choice([1.0, 8.0], size=(n, 1))
        measured[:, 2] += RNG.choice([0.0, 2 * np.pi, -4 * np.pi], size=n)  # headings a turn apart
        want, jumped = _fused_numpy(estimate, measured, applied, dt, gain, std, gate)
        jumps.update(jumped.tolist())
        held = np.ones(1, dtype=np.int64)
        got = estimate.copy()
        fuse_estimate(got, held, measured, applied, (dt, gain, gate * np.where(std > 0, std, np.inf)))
        assert np.array_equal(got, want)
    assert jumps == {True, False}  # both the correction and the reset ran
    first, held = np.full((n, 4), np.nan), np.zeros(1, dtype=np.int64)
    fuse_estimate(first, held, measured, applied, (dt, gain, gate * std))
    assert np.array_equal(first, measured) and held[0] == 1  # the first update takes the measurement


@pytest.mark.parametrize("d", [1, 2, 5])
def test_the_delay_line_is_a_first_in_first_out_queue_of_d_steps(d: int) -> None:
    from formation_mpc.core.sim_kernels import delay_inputs

    n = 3
    queue = [np.zeros((n, 2))] * d  # the list the plant kept: append the new, pop the oldest
    line, at = np.zeros((d, n, 2)), np.zeros(1, dtype=np.int64)
    for _ in range(4 * d + 3):
        u = RNG.normal(size=(n, 2))
        queue.append(u.copy())
        want = queue.pop(0)
        out = np.full((n, 2), np.nan)
        delay_inputs(line, at, u, out)
        assert np.array_equal(out, want)


def test_the_stop_fault_kernels_are_the_plants_numpy_rules() -> None:
    from formation_mpc.core.sim_kernels import hold_stopped, stop_fault_inputs
    from formation_mpc.sim.safety_filter import braking_inputs

    n, dt, dw = 4, 0.05, 0.3 * 0.05
    for trial in range(200):
        state, applied, u_prev = _states(n), RNG.normal(size=(n, 2)), RNG.normal(size=(n, 2))
        stopped = RNG.uniform(size=n) > 0.7
        r, decel = int(RNG.integers(0, n)), (0.0 if trial % 3 == 0 else float(RNG.uniform(0.5, 4.0)))
        want_state, want_applied = state.copy(), applied.copy()
        if decel == 0.0 or stopped[r]:  # the readable rule: speed to 0 at once, inputs 0
            want_state[r, 3] = 0.0
            want_applied[r] = 0.0
        else:  # brake at the fault's deceleration, yaw rate toward 0: the backup policy's inputs
            want_applied[r] = braking_inputs(state[r : r + 1], u_prev[r : r + 1], decel, dw, dt)[0]
        stop_fault_inputs(r, state, applied, u_prev, stopped, (decel, dw, dt))
        assert np.array_equal(state, want_state) and np.array_equal(applied, want_applied)
        before, after = _states(n), _states(n)
        after[r, 3] = 0.0 if trial % 2 else after[r, 3]
        want, want_stopped = after.copy(), stopped.copy()
        if stopped[r] or abs(after[r, 3]) < 1e-12:
            if stopped[r]:
                want[r] = before[r]
            want[r, 3] = 0.0
            want_stopped[r] = True
        hold_stopped(r, before[r].copy(), after, stopped)
        assert np.array_equal(after, want) and np.array_equal(stopped, want_stopped)


@pytest.mark.parametrize("seed", range(3))
def test_the_noise_draws_are_numpys_bit_for_bit(seed: int) -> None:
    from formation_mpc.core.sim_kernels import actuate_into, measure_into

    rng = np.random.default_rng(seed)
    state, u = rng.normal(size=(5, 4)), rng.normal(size=(5, 2))
    std = np.array([0.02, 0.02, 0.01, 0.03])
    ours, theirs = np.random.default_rng(100 + seed), np.random.default_rng(100 + seed)
    measured = np.empty((5, 4))
    measure_into(state, ours, std, measured)
    np.testing.assert_array_equal(measured, state + theirs.normal(0.0, 1.0, state.shape) * std)
    applied = np.empty((5, 2))
    actuate_into(u, ours, 0.07, applied)
    np.testing.assert_array_equal(applied, u + theirs.normal(0.0, 0.07, u.shape))
    assert ours.bit_generator.state == theirs.bit_generator.state
    before = ours.bit_generator.state  # no noise: no draw
    measure_into(state, ours, np.zeros(4), measured)
    actuate_into(u, ours, 0.0, applied)
    np.testing.assert_array_equal(measured, state)
    np.testing.assert_array_equal(applied, u)
    assert ours.bit_generator.state == before


def test_the_plants_braking_inputs_are_the_clipped_rule_as_it_reads() -> None:
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.plant import Plant

    settings = resolve_settings("dual", None, [])
    rng = np.random.default_rng(4)
    plant = Plant(settings, np.zeros((6, 4)), rng)
    plant.state = np.column_stack([np.zeros((6, 3)), np.array([3.0, 0.5, 0.0, -0.2, 1e-3, -4.0])])
    plant.u_prev = np.column_stack([np.zeros(6), np.array([0.5, -0.5, 0.01, -0.01, 0.0, 2.0])])
    lim, dt = settings.limits, settings.mpc.dt
    step_w = lim.domega_max * dt
    a = np.clip(-plant.state[:, 3] / dt, -lim.a_max, lim.a_max)
    omega = np.clip(0.0, plant.u_prev[:, 1] - step_w, plant.u_prev[:, 1] + step_w)
    np.testing.assert_array_equal(plant.braking_inputs(), np.column_stack([a, omega]))
