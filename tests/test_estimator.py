"""The estimator: its covariance against Monte Carlo on the plant, its consistency, its hook in a run."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from formation_mpc.api import simulate
from formation_mpc.experiments.estimator_check import check_consistency, turning_inputs
from formation_mpc.sim.ekf import Ekf, NoiseModel, nees
from formation_mpc.world.model import step

NOISE = NoiseModel(position_std=0.02, heading_std=0.02, speed_std=0.02, accel_std=0.04, yaw_rate_std=0.04)
X0 = np.array([0.0, 0.0, 0.3, 0.5])


@pytest.fixture(scope="module")
def matched():
    return check_consistency(NOISE, NOISE, turning_inputs(200), X0, dt=0.05, runs=2000, seed=7)


def test_error_covariance_matches_monte_carlo(matched):
    # 2000 trajectories: a sample variance over the true one has sd sqrt(2/1999) = 0.032
    low = stats.chi2.ppf(0.005, 1999) / 1999
    high = stats.chi2.ppf(0.995, 1999) / 1999
    outside = np.mean((matched.variance_ratio < low) | (matched.variance_ratio > high), axis=0)
    assert np.all(outside <= 0.05), outside  # 1% expected per state for a right P
    assert np.all(np.abs(np.mean(matched.variance_ratio, axis=0) - 1.0) < 0.03)


def test_nees_is_consistent(matched):
    assert matched.nees_inside >= 0.95
    assert abs(float(np.mean(matched.nees_mean)) - 4.0) < 0.1


def test_filter_beats_the_raw_measurement(matched):
    assert matched.position_rmse_filtered_m < 0.6 * matched.position_rmse_measured_m


def test_an_overconfident_filter_fails_the_check():
    overconfident = NoiseModel(0.02, 0.02, 0.02, accel_std=0.004, yaw_rate_std=0.004)
    truth = NoiseModel(0.02, 0.02, 0.02, accel_std=0.4, yaw_rate_std=0.4)
    check = check_consistency(truth, overconfident, turning_inputs(100), X0, dt=0.05, runs=500, seed=1)
    assert check.nees_inside < 0.5
    assert float(np.mean(check.nees_mean)) > 6.0


def test_one_step_equals_the_kalman_equations_written_out():
    ekf = Ekf(NOISE, 0.05)
    z0 = np.array([[1.0, 2.0, 0.5, 1.0]])
    ekf.correct(z0)
    u = np.array([[0.5, 0.2]])
    ekf.predict(u)
    # predicted mean and covariance by finite differences of the plant
    f = lambda x: step(x, u[0], 0.05)  # noqa: E731
    F = np.column_stack([(f(z0[0] + h) - f(z0[0] - h)) / 2e-6 for h in np.eye(4) * 1e-6])
    B = np.zeros((4, 2))
    B[3, 0] = B[2, 1] = 0.05
    P = F @ NOISE.measurement_covariance() @ F.T + B @ NOISE.input_covariance() @ B.T
    assert np.allclose(ekf.x[0], f(z0[0]))
    assert np.allclose(ekf.P[0], P, atol=1e-12)
    z1 = np.array([[1.06, 2.0, 0.52, 1.0]])
    K = P @ np.linalg.inv(P + NOISE.measurement_covariance())
    x_new = f(z0[0]) + K @ (z1[0] - f(z0[0]))
    assert np.allclose(ekf.correct(z1)[0], x_new)
    assert np.allclose(ekf.P[0], (np.eye(4) - K) @ P, atol=1e-12)
    assert nees(np.zeros((1, 4)), ekf.P)[0] == 0.0


def test_heading_innovation_is_wrapped():
    ekf = Ekf(NOISE, 0.05)
    ekf.correct(np.array([[0.0, 0.0, np.pi - 0.01, 0.0]]))
    out = ekf.correct(np.array([[0.0, 0.0, -np.pi + 0.01, 0.0]]))
    assert abs(abs(out[0, 2]) - np.pi) < 0.02  # not pulled through 0


NOISY = [
    "noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04",
    "mpc.horizon=10",
]


def test_a_run_plans_from_the_estimate_and_repeats():
    with_filter = [*NOISY, "estimator.enabled=true"]
    a = simulate(strategy="dual", path="curved", overrides=with_filter, seed=3, duration_s=4.0)
    b = simulate(strategy="dual", path="curved", overrides=with_filter, seed=3, duration_s=4.0)
    raw = simulate(strategy="dual", path="curved", overrides=NOISY, seed=3, duration_s=4.0)
    assert np.array_equal(a.log.states, b.log.states)
    # the filter changes what the controllers see, so the team moves differently ...
    assert not np.allclose(a.log.states, raw.log.states)
    # ... and shakes less: the inputs change less from step to step
    assert a.metrics["control_effort"] < 0.7 * raw.metrics["control_effort"]
