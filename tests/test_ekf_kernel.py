"""The compiled EKF kernels (core/ekf_kernel.py) against the Kalman equations written out in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.sim.ekf import Ekf, NoiseModel
from formation_mpc.world.model import linearize, step, wrap_angle

NOISE = NoiseModel(position_std=0.02, heading_std=0.03, speed_std=0.01, accel_std=0.05, yaw_rate_std=0.07)
DT = 0.05


def _oracle_predict(x, P, u, model: NoiseModel, dt: float):  # noqa: ANN001, ANN202
    """The filter's prediction in numpy: the step and its Jacobians from world.model."""
    F, B, _ = linearize(x, u, dt)
    Q = model.input_covariance()
    return step(x, u, dt), F @ P @ np.swapaxes(F, 1, 2) + B @ Q @ np.swapaxes(B, 1, 2)


def _oracle_correct(x, P, z, R):  # noqa: ANN001, ANN202
    """The filter's correction in numpy: K = P S^-1 by a linear solve, the Joseph form."""
    innovation = z - x
    innovation[:, 2] = wrap_angle(innovation[:, 2])
    K = np.swapaxes(np.linalg.solve(P + R, P), 1, 2)
    IK = np.eye(4) - K
    P_new = IK @ P @ np.swapaxes(IK, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
    return x + np.einsum("nij,nj->ni", K, innovation), P_new


def _random_covariances(rng: np.random.Generator, n: int) -> np.ndarray:
    G = rng.normal(size=(n, 4, 6)) * np.array([0.05, 0.05, 0.02, 0.03])[None, :, None]
    return G @ np.swapaxes(G, 1, 2) + 1e-6 * np.eye(4)


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


@pytest.mark.parametrize("seed", range(5))
def test_predict_equals_the_numpy_prediction(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n), rng.uniform(-1, 2, n)])
    P = _random_covariances(rng, n)
    u = rng.uniform(-1, 1, (n, 2))
    ekf = Ekf(NOISE, DT)
    xs, Ps = ekf.arrays(n)[:2]
    xs[:], Ps[:] = x, P
    ekf.held[0] = 1
    ekf.predict(u)
    want_x, want_P = _oracle_predict(x, P, u, NOISE, DT)
    assert _close(ekf.x, want_x) < 1e-14
    assert _close(ekf.P, want_P) < 1e-13


@pytest.mark.parametrize("seed", range(5))
def test_correct_equals_the_numpy_correction(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = 7
    x = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-4, 4, n), rng.uniform(-1, 2, n)])
    P = _random_covariances(rng, n)
    z = x + rng.normal(size=(n, 4)) * 0.05
    z[0, 2] = x[0, 2] + 2 * np.pi - 0.01  # an innovation that must be wrapped
    ekf = Ekf(NOISE, DT)
    xs, Ps = ekf.arrays(n)[:2]
    xs[:], Ps[:] = x, P
    ekf.held[0] = 1
    out = ekf.correct(z)
    want_x, want_P = _oracle_correct(x, P, z, NOISE.measurement_covariance())
    assert _close(out, want_x) < 1e-13
    assert _close(ekf.P, want_P) < 1e-12
    assert np.allclose(ekf.P, np.swapaxes(ekf.P, 1, 2), rtol=0, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(ekf.P) > 0)


def test_a_gain_that_needs_pivoting() -> None:
    # a covariance whose first column is tiny next to the others: elimination without row exchanges
    # divides by ~1e-10
    P = np.array([[[1e-10, 0.3, 0.0, 0.0], [0.3, 2.0, 0.1, 0.0], [0.0, 0.1, 1.0, 0.2], [0.0, 0.0, 0.2, 1.5]]])
    R = np.diag([1e-12, 1.0, 1.0, 1.0])
    P[0] = P[0] @ P[0].T  # positive definite, badly scaled
    x = np.zeros((1, 4))
    z = np.array([[0.1, -0.2, 0.3, 0.05]])
    ekf = Ekf(NOISE, DT)
    ekf.R = R
    xs, Ps = ekf.arrays(1)[:2]
    xs[:], Ps[:] = x, P
    ekf.held[0] = 1
    out = ekf.correct(z)
    want_x, want_P = _oracle_correct(x, P, z, R)
    assert _close(out, want_x) < 1e-10
    assert _close(ekf.P, want_P) < 1e-10


def test_a_long_filter_run_stays_with_the_numpy_filter() -> None:
    rng = np.random.default_rng(3)
    n, R = 4, NOISE.measurement_covariance()
    truth = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-3, 3, n), np.full(n, 0.8)])
    ekf = Ekf(NOISE, DT)
    x = truth + rng.normal(size=(n, 4)) * 0.02
    P = np.broadcast_to(R, (n, 4, 4)).copy()
    ekf.correct(x)
    assert np.array_equal(ekf.x, x) and np.array_equal(ekf.P, P)
    for _ in range(400):
        u = rng.uniform(-0.5, 0.5, (n, 2))
        truth = step(truth, u + rng.normal(size=(n, 2)) * 0.05, DT)
        z = truth + rng.normal(size=(n, 4)) * 0.02
        ekf.predict(u)
        x, P = _oracle_predict(x, P, u, NOISE, DT)
        out = ekf.correct(z)
        x, P = _oracle_correct(x, P, z, R)
    assert _close(out, x) < 1e-12
    assert _close(ekf.P, P) < 1e-12


def test_the_filter_refuses_predicting_before_a_measurement_and_wrong_shapes() -> None:
    ekf = Ekf(NOISE, DT)
    assert ekf.x is None and ekf.P is None
    with pytest.raises(RuntimeError, match="no estimate yet"):
        ekf.predict(np.zeros((2, 2)))
    ekf.correct(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="inputs of shape"):
        ekf.predict(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="measurements of shape"):
        ekf.correct(np.zeros((2, 3)))
