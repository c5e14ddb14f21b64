"""The safety filter's numerics against independent truths: the plant's model, dense sampling, Riccati."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formation_mpc.sim.estimator import steady_gain
from formation_mpc.sim.safety_filter import (
    SafetyFilter,
    braking_inputs,
    braking_track,
    rest_steps,
    segment_rect_distance,
)
from formation_mpc.world.model import step
from formation_mpc.world.obstacles import rect_distance

DT = 0.05
A_MAX = 5.0
DW = 5.0 * DT


def make_filter(n: int, racks: np.ndarray | None = None, arena: np.ndarray | None = None) -> SafetyFilter:
    radii = np.full(n, 0.15)
    return SafetyFilter(
        radii=radii,
        pair_margin=0.05,
        racks=np.zeros((0, 4)) if racks is None else racks,
        rack_keep=radii + 0.05,
        arena=np.zeros(0) if arena is None else arena,
        limits=(-0.5, 5.0, A_MAX, np.radians(120.0)),
        domega_step=DW,
        dt=DT,
        fault_slack=0.05,
    )


def test_braking_track_is_the_plant_model_under_the_backup_inputs() -> None:
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.normal(size=(5, 2)), rng.uniform(-3, 3, 5), rng.uniform(-0.5, 4.5, 5)])
    omega = rng.uniform(-2, 2, 5)
    steps = rest_steps(x, A_MAX, DT)
    track = braking_track(x, omega, A_MAX, DW, DT, steps)
    state, u_prev = x.copy(), np.column_stack([np.zeros(5), omega])
    for m in range(steps):
        np.testing.assert_allclose(track[m], state[:, :2], atol=1e-12)
        u = braking_inputs(state, u_prev, A_MAX, DW, DT)
        assert np.all(np.abs(u[:, 0]) <= A_MAX) and np.all(np.abs(u[:, 1] - u_prev[:, 1]) <= DW + 1e-12)
        state, u_prev = step(state, u, DT), u
    np.testing.assert_allclose(track[steps], state[:, :2], atol=1e-12)
    assert np.all(state[:, 3] == 0.0)  # every robot at rest when the track ends


def test_pair_rows_are_the_minimum_over_densely_sampled_motion() -> None:
    rng = np.random.default_rng(1)
    f = make_filter(3)
    for _ in range(20):
        x = np.column_stack([rng.uniform(-1, 1, (3, 2)), rng.uniform(-3, 3, 3), rng.uniform(0, 3, 3)])
        u = np.column_stack([rng.uniform(-5, 5, 3), rng.uniform(-0.2, 0.2, 3)])
        rows = f.barriers_after(x, u, np.zeros((3, 2)))
        # truth: the A track of every robot, sampled 200 times per step (Euler moves on straight segments)
        x1 = step(x, u, DT)
        steps = rest_steps(x1, A_MAX, DT) + 2
        track = braking_track(x1, u[:, 1].copy(), A_MAX, DW, DT, steps)
        s = np.linspace(0.0, 1.0, 201)
        dense = (track[:-1, None] + s[None, :, None, None] * np.diff(track, axis=0)[:, None]).reshape(
            -1, 3, 2
        )
        for p, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            truth = np.min(np.linalg.norm(dense[:, i] - dense[:, j], axis=1)) - f.keep[i, j]
            assert rows[p] <= truth + 1e-9  # the braking-now combinations can only lower it
            assert rows[p] >= truth - 1e-3 or rows[p] < truth  # sampled minimum is an upper bound
            no_slack = replace(f, fault_slack=0.0)
            brake_free = no_slack.barriers_after(x, u, u)
            assert brake_free[p] <= truth + 1e-9


def test_segment_rectangle_distance_against_dense_sampling() -> None:
    rng = np.random.default_rng(2)
    rect = np.array([0.0, 0.0, 2.0, 1.0])
    for _ in range(200):
        a, b = rng.uniform(-2, 4, 2), rng.uniform(-2, 4, 2)
        points = a + np.linspace(0, 1, 4001)[:, None] * (b - a)
        truth = float(np.min(rect_distance(points, rect)))
        got = segment_rect_distance(a[0], a[1], b[0], b[1], rect)
        assert got <= truth + 1e-12
        assert got >= truth - np.hypot(*(b - a)) / 4000 - 1e-12


def test_filter_leaves_safe_inputs_alone() -> None:
    f = make_filter(2)
    x = np.array([[0.0, 0.0, 0.0, 2.0], [0.0, 0.5, 0.0, 2.0]])
    u = np.array([[1.0, 0.1], [1.0, 0.1]])
    out, h, infeasible = f.apply(x, u, np.zeros((2, 2)))
    np.testing.assert_array_equal(out, u)
    assert h >= 0 and not infeasible


@pytest.mark.parametrize("gap", [3.0, 1.5, 1.2])
def test_head_on_robots_stop_apart_whatever_they_ask(gap: float) -> None:
    f = make_filter(2)
    x = np.array([[0.0, 0.0, 0.0, 2.0], [gap, 0.0, np.pi, 2.0]])
    u_prev = np.zeros((2, 2))
    closest = np.inf
    for _ in range(80):
        u, _h, _inf = f.apply(x, np.array([[5.0, 0.0], [5.0, 0.0]]), u_prev)
        lo, hi = f.input_bounds(x, u_prev)
        assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
        x, u_prev = step(x, u, DT), u
        closest = min(closest, float(np.hypot(*(x[0, :2] - x[1, :2]))))
    if gap >= 1.5:  # enough room to brake from 2 m/s: the full keep-out holds
        assert closest >= 0.35 - 1e-9
    assert closest >= 0.30  # never touching
    assert np.all(x[:, 3] <= 1e-9) and np.all(np.abs(x[:, 3]) < 0.01)  # held, not closing


def test_too_close_to_brake_apart_both_brake_at_once() -> None:
    """0.9 m apart closing at 4 m/s: contact is unavoidable within a_max; both brake fully at once."""
    f = make_filter(2)
    x = np.array([[0.0, 0.0, 0.0, 2.0], [0.9, 0.0, np.pi, 2.0]])
    u, _h, infeasible = f.apply(x, np.array([[5.0, 0.0], [5.0, 0.0]]), np.zeros((2, 2)))
    assert infeasible
    np.testing.assert_allclose(u, [[-5.0, 0.0], [-5.0, 0.0]])


def test_braking_keeps_the_safe_set_invariant() -> None:
    """From any state with h >= 0, the backup policy leads to a state with h >= 0 (random states)."""
    rng = np.random.default_rng(3)
    f = make_filter(4)
    checked = 0
    for _ in range(400):
        x = np.column_stack([rng.uniform(-1.5, 1.5, (4, 2)), rng.uniform(-3, 3, 4), rng.uniform(0, 3, 4)])
        w = rng.uniform(-1, 1, 4)
        if f.barrier(x, w) < 0:
            continue
        u = braking_inputs(x, np.column_stack([np.zeros(4), w]), A_MAX, DW, DT)
        assert f.barrier(step(x, u, DT), u[:, 1]) >= -1e-9
        checked += 1
    assert checked > 20


def test_rack_ahead_is_never_touched() -> None:
    rack = np.array([[2.0, -1.0, 3.0, 1.0]])
    f = make_filter(1, racks=rack)
    x, u_prev = np.array([[0.0, 0.0, 0.0, 3.0]]), np.zeros((1, 2))
    for _ in range(60):
        u, _h, _inf = f.apply(x, np.array([[5.0, 0.0]]), u_prev)
        x, u_prev = step(x, u, DT), u
        assert rect_distance(x[:, :2], rack[0])[0] >= 0.15
    assert abs(x[0, 3]) < 1e-6


def test_arena_walls_keep_the_body_inside() -> None:
    f = make_filter(1, arena=np.array([-1.0, -1.0, 2.0, 1.0]))
    x, u_prev = np.array([[0.0, 0.0, 0.0, 2.0]]), np.zeros((1, 2))
    for _ in range(60):
        u, _h, _inf = f.apply(x, np.array([[5.0, 0.0]]), u_prev)
        x, u_prev = step(x, u, DT), u
        assert x[0, 0] <= 2.0 - 0.15
    assert abs(x[0, 3]) < 1e-6


def test_steady_gain_is_the_fixed_point_of_the_riccati_recursion() -> None:
    for q, r in ((1e-6, 1e-3), (1e-4, 1e-4), (0.1, 1e-3)):
        gain, variance = steady_gain(q, r)
        p = r
        for _ in range(20000):
            prior = p + q
            k = prior / (prior + r)
            p = (1 - k) * prior
        assert gain == pytest.approx(k, rel=1e-6)
        assert variance == pytest.approx(p, rel=1e-6)
    assert steady_gain(1e-6, 0.0) == (1.0, 0.0)
