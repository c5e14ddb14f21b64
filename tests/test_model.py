"""Unicycle model: the step against eqs. 4-7, its linearization against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.world.model import linearize, rollout, rollouts_at_rest, step, wrap_angle

DT = 0.05
N_POINTS = 24


def random_points(seed: int, count: int = N_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """States (count, 4) and inputs (count, 2) spread over headings, speeds and inputs."""
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [
            rng.uniform(-20.0, 20.0, count),
            rng.uniform(-20.0, 20.0, count),
            rng.uniform(-2 * np.pi, 2 * np.pi, count),
            rng.uniform(-1.0, 5.0, count),
        ]
    )
    u = np.column_stack([rng.uniform(-5.0, 5.0, count), rng.uniform(-2.1, 2.1, count)])
    return x, u


def finite_difference_jacobians(x: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of :func:`step` in the state and the input at one point."""
    eps = 1e-6
    jac_x = np.empty((4, 4))
    jac_u = np.empty((4, 2))
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps
        jac_x[:, j] = (step(x + e, u, dt) - step(x - e, u, dt)) / (2 * eps)
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        jac_u[:, j] = (step(x, u + e, dt) - step(x, u - e, dt)) / (2 * eps)
    return jac_x, jac_u


def test_step_matches_hand_computed_values() -> None:
    # heading pi/2 at 2 m/s for 0.1 s: x unchanged, y + 0.2 m
    out = step(np.array([1.0, 2.0, np.pi / 2, 2.0]), np.array([1.5, -0.5]), 0.1)
    np.testing.assert_allclose(out, [1.0, 2.2, np.pi / 2 - 0.05, 2.15], atol=1e-15)
    # heading pi at 1 m/s: moves in -x
    out = step(np.array([0.0, 0.0, np.pi, 1.0]), np.array([0.0, 0.0]), 0.5)
    np.testing.assert_allclose(out, [-0.5, 0.0, np.pi, 1.0], atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1])
def test_step_matches_closed_form_of_eqs_4_to_7(seed: int) -> None:
    x, u = random_points(seed)
    for xi, ui in zip(x, u, strict=True):
        px, py, theta, v = xi
        a, omega = ui
        expected = [
            px + v * np.cos(theta) * DT,
            py + v * np.sin(theta) * DT,
            theta + omega * DT,
            v + a * DT,
        ]
        np.testing.assert_allclose(step(xi, ui, DT), expected, rtol=0, atol=1e-12)


def test_step_broadcasts_over_robots_and_checks_shapes() -> None:
    x, u = random_points(3, count=6)
    batched = step(x, u, DT)
    assert batched.shape == (6, 4)
    for i in range(6):
        np.testing.assert_array_equal(batched[i], step(x[i], u[i], DT))
    with pytest.raises(ValueError):
        step(np.zeros(3), np.zeros(2), DT)
    with pytest.raises(ValueError):
        step(np.zeros(4), np.zeros(3), DT)


@pytest.mark.parametrize("seed", [10, 11])
def test_jacobians_match_central_differences(seed: int) -> None:
    x, u = random_points(seed)
    A, B, _ = linearize(x, u, DT)
    assert A.shape == (N_POINTS, 4, 4) and B.shape == (N_POINTS, 4, 2)
    for k in range(N_POINTS):
        jac_x, jac_u = finite_difference_jacobians(x[k], u[k], DT)
        # truncation error O(eps^2) ~ 1e-12 and rounding ~ 1e-16 * 20 / 1e-6 ~ 1e-9
        np.testing.assert_allclose(A[k], jac_x, rtol=0, atol=1e-7)
        np.testing.assert_allclose(B[k], jac_u, rtol=0, atol=1e-7)


@pytest.mark.parametrize("seed", [20, 21])
def test_affine_term_makes_the_model_exact_at_the_linearization_point(seed: int) -> None:
    x, u = random_points(seed)
    A, B, C = linearize(x, u, DT)
    for k in range(N_POINTS):
        expected_c = step(x[k], u[k], DT) - A[k] @ x[k] - B[k] @ u[k]
        np.testing.assert_allclose(C[k], expected_c, rtol=0, atol=1e-12)
    # the paper's C = 0 would be wrong away from the origin
    assert np.max(np.abs(C)) > 1e-2


@pytest.mark.parametrize("seed", [30, 31])
def test_linear_model_error_is_second_order(seed: int) -> None:
    x, u = random_points(seed)
    rng = np.random.default_rng(seed + 100)
    A, B, C = linearize(x, u, DT)
    for k in range(N_POINTS):
        dx = rng.normal(size=4)
        du = rng.normal(size=2)
        dx[2] = 1.0  # the nonlinearity lives in theta (and theta * v): always perturb it
        errors = []
        for eps in (1e-2, 5e-3, 2.5e-3):
            xp, up = x[k] + eps * dx, u[k] + eps * du
            linear = A[k] @ xp + B[k] @ up + C[k]
            errors.append(np.linalg.norm(step(xp, up, DT) - linear))
        errors = np.array(errors)
        # halving eps divides an O(eps^2) error by 4 (an O(eps) error would only halve)
        ratios = errors[:-1] / errors[1:]
        assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios
        # and the error is small in absolute terms: |d2f| <= dt * (|v| + 1) * |d|^2
        bound = DT * (abs(x[k, 3]) + 1.0) * (1e-2 * np.linalg.norm(dx)) ** 2
        assert errors[0] <= bound


def test_linearize_accepts_a_single_point() -> None:
    x, u = random_points(40, count=1)
    A, B, C = linearize(x[0], u[0], DT)
    assert A.shape == (1, 4, 4) and B.shape == (1, 4, 2) and C.shape == (1, 4)


def test_rollout_repeats_step() -> None:
    x, u = random_points(50, count=7)
    states = rollout(x[0], u, DT)
    assert states.shape == (8, 4)
    np.testing.assert_array_equal(states[0], x[0])
    for k in range(7):
        np.testing.assert_array_equal(states[k + 1], step(states[k], u[k], DT))


def test_rollout_is_step_after_step_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    for scale in (1e-3, 1.0, 100.0):
        for _ in range(300):
            x0 = rng.normal(0.0, [10.0, 10.0, 4.0, 2.0]) * scale
            u = rng.normal(0.0, 2.0, (5, 2))
            want = [x0]
            for k in range(5):
                want.append(step(want[-1], u[k], DT))
            assert rollout(x0, u, DT).tobytes() == np.array(want).tobytes()


def test_rollout_at_constant_speed_is_a_straight_line() -> None:
    x0 = np.array([1.0, -2.0, np.pi / 6, 2.0])
    states = rollout(x0, np.zeros((10, 2)), 0.1)
    k = np.arange(11)
    np.testing.assert_allclose(states[:, 0], 1.0 + k * 0.2 * np.cos(np.pi / 6), atol=1e-12)
    np.testing.assert_allclose(states[:, 1], -2.0 + k * 0.2 * np.sin(np.pi / 6), atol=1e-12)
    np.testing.assert_allclose(states[:, 2:], np.tile([np.pi / 6, 2.0], (11, 1)), atol=0)


def test_wrap_angle_range_and_equivalence() -> None:
    angles = np.concatenate([np.linspace(-20.0, 20.0, 2001), [-np.pi, np.pi, 0.0, 3 * np.pi]])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -np.pi) and np.all(wrapped < np.pi)
    turns = (angles - wrapped) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    assert float(wrap_angle(0.5)) == pytest.approx(0.5)
    assert float(wrap_angle(np.pi)) == pytest.approx(-np.pi)
    assert float(wrap_angle(-np.pi / 2 + 4 * np.pi)) == pytest.approx(-np.pi / 2)


def test_rollouts_at_rest_are_each_robot_s_rollout_of_zero_inputs_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for trial in range(300):
        n, horizon = int(rng.integers(1, 8)), int(rng.integers(0, 25))
        dt = float(rng.choice([0.05, 0.1, 1e-3]))
        x0 = rng.normal(0.0, 10.0, (n, 4))
        if trial % 3 == 0:
            x0[:, 3] = rng.choice([0.0, -0.0, 1.5], n)
        if trial % 5 == 0:
            x0[:, 2] = rng.choice([0.0, -0.0, np.pi, -np.pi / 2], n)
        if trial % 7 == 0:
            x0[:, :2] = rng.choice([0.0, -0.0], (n, 2))
        want = np.stack([rollout(x, np.zeros((horizon, 2)), dt) for x in x0])
        assert rollouts_at_rest(x0, horizon, dt).tobytes() == want.tobytes()
