"""Monte Carlo check of the estimator: its covariance against the spread of its errors on the plant.

Many independent robots run the same commanded inputs through the plant of
:mod:`formation_mpc.world.model`, with input noise and measurement noise drawn
as the filter assumes; each is filtered by :class:`~formation_mpc.sim.ekf.Ekf`.
At every step the sample covariance of the estimation errors is compared with
the filter's mean covariance, and the normalized estimation error squared
(NEES) is averaged over the robots: for a consistent filter it is 4 on
average, and ``runs`` times its average is chi-square with ``4 runs`` degrees
of freedom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from formation_mpc.sim.ekf import Ekf, NoiseModel, nees
from formation_mpc.world.model import step, wrap_angle


@dataclass(frozen=True)
class ConsistencyCheck:
    """Monte Carlo statistics of a filter, one entry per step after the first measurement.

    Attributes
    ----------
    runs : int
        Independent trajectories.
    variance_ratio : ndarray, shape (K, 4)
        Sample variance of each state's error over the filter's mean variance.
    nees_mean : ndarray, shape (K,)
        Mean NEES over the trajectories (4 for a consistent filter).
    nees_bounds : tuple of float
        Two-sided 99% bounds of ``nees_mean`` for a consistent filter.
    position_rmse_filtered_m, position_rmse_measured_m : float
        Root mean square position error of the estimates and of the raw
        measurements, over all steps and trajectories (m).
    """

    runs: int
    variance_ratio: np.ndarray
    nees_mean: np.ndarray
    nees_bounds: tuple[float, float]
    position_rmse_filtered_m: float
    position_rmse_measured_m: float

    @property
    def nees_inside(self) -> float:
        """Share of the steps whose mean NEES lies within the 99% bounds."""
        low, high = self.nees_bounds
        return float(np.mean((self.nees_mean >= low) & (self.nees_mean <= high)))


def check_consistency(
    truth: NoiseModel,
    assumed: NoiseModel,
    inputs: np.ndarray,
    x0: np.ndarray,
    dt: float,
    runs: int = 2000,
    seed: int = 0,
) -> ConsistencyCheck:
    """Run ``runs`` seeded trajectories of the plant under ``inputs`` (K, 2) from ``x0`` (4,).

    Parameters
    ----------
    truth : NoiseModel
        Noise drawn in the plant and the measurements.
    assumed : NoiseModel
        The filter's model of it.
    inputs : ndarray, shape (K, 2)
        Commanded inputs ``[a, omega]`` of every step (m/s^2, rad/s).
    x0 : ndarray, shape (4,)
        Start state (m, m, rad, m/s).
    dt : float
        Step length (s).
    runs : int
        Trajectories.
    seed : int
        Seed of the draws.
    """
    rng = np.random.default_rng(seed)
    meas_std = np.sqrt(np.diag(truth.measurement_covariance()))
    in_std = np.sqrt(np.diag(truth.input_covariance()))
    x = np.broadcast_to(np.asarray(x0, dtype=float), (runs, 4)).copy()
    ekf = Ekf(assumed, dt)
    ekf.correct(x + rng.normal(0.0, 1.0, (runs, 4)) * meas_std)
    ratios, nees_means, sq_filtered, sq_measured = [], [], [], []
    for u in np.asarray(inputs, dtype=float):
        command = np.broadcast_to(u, (runs, 2))
        x = step(x, command + rng.normal(0.0, 1.0, (runs, 2)) * in_std, dt)
        z = x + rng.normal(0.0, 1.0, (runs, 4)) * meas_std
        ekf.predict(command)
        estimate = ekf.correct(z)
        error = estimate - x
        error[:, 2] = wrap_angle(error[:, 2])
        assert ekf.P is not None
        ratios.append(np.var(error, axis=0, ddof=1) / np.mean(np.diagonal(ekf.P, axis1=1, axis2=2), axis=0))
        nees_means.append(float(np.mean(nees(error, ekf.P))))
        sq_filtered.append(np.sum(error[:, :2] ** 2, axis=1))
        sq_measured.append(np.sum((z - x)[:, :2] ** 2, axis=1))
    dof = 4 * runs
    bounds = (float(stats.chi2.ppf(0.005, dof)) / runs, float(stats.chi2.ppf(0.995, dof)) / runs)
    return ConsistencyCheck(
        runs=runs,
        variance_ratio=np.array(ratios),
        nees_mean=np.array(nees_means),
        nees_bounds=bounds,
        position_rmse_filtered_m=float(np.sqrt(np.mean(sq_filtered) / 2)),
        position_rmse_measured_m=float(np.sqrt(np.mean(sq_measured) / 2)),
    )


def turning_inputs(steps: int = 200) -> np.ndarray:
    """A test manoeuvre (steps, 2): accelerate, turn left then right, brake (m/s^2, rad/s)."""
    k = np.arange(steps)
    a = np.where(k < steps // 4, 2.0, np.where(k > 3 * steps // 4, -1.5, 0.0))
    omega = 1.0 * np.sin(2.0 * np.pi * k / steps)
    return np.column_stack([a, omega])
