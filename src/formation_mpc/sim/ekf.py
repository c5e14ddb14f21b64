"""State estimation: an extended Kalman filter per robot on the unicycle.

Each robot predicts its own state with the inputs it commanded (its odometry)
through the forward-Euler unicycle of :mod:`formation_mpc.world.model`, and
corrects the prediction with the noisy measurement of its state ``[x, y,
theta, v]``. The filter's noise model:

* process: the applied input is the commanded one plus white noise of
  standard deviations ``accel_std`` (m/s^2) and ``yaw_rate_std`` (rad/s), so
  ``Q = B diag(accel_std^2, yaw_rate_std^2) B^T``;
* measurement: ``z = x + v`` with ``v`` white, of standard deviations
  ``position_std`` (m, per axis), ``heading_std`` (rad) and ``speed_std``
  (m/s), ``R = diag(...)``.

All robots are filtered at once: the state is ``(n, 4)`` and the covariance
``(n, 4, 4)``. Pure numerics: no I/O, no random draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.settings.schema import Settings

_VARIANCE_FLOOR = 1e-12  # keeps R invertible when a noise level is set to 0


@dataclass(frozen=True)
class NoiseModel:
    """The filter's assumed noise, as standard deviations.

    Attributes
    ----------
    position_std : float
        Measurement noise of x and y (m).
    heading_std : float
        Measurement noise of the heading (rad).
    speed_std : float
        Measurement noise of the speed (m/s).
    accel_std : float
        Noise on the applied acceleration (m/s^2).
    yaw_rate_std : float
        Noise on the applied yaw rate (rad/s).
    """

    position_std: float
    heading_std: float
    speed_std: float
    accel_std: float
    yaw_rate_std: float

    def measurement_covariance(self) -> np.ndarray:
        """``R`` (4, 4): diagonal, in m^2, rad^2, (m/s)^2."""
        std = np.array([self.position_std, self.position_std, self.heading_std, self.speed_std])
        return np.diag(np.maximum(std**2, _VARIANCE_FLOOR))

    def input_covariance(self) -> np.ndarray:
        """Covariance (2, 2) of the input noise, in (m/s^2)^2 and (rad/s)^2."""
        return np.diag([self.accel_std**2, self.yaw_rate_std**2])


class Ekf:
    """Extended Kalman filter of ``n`` robots' unicycle states.

    The filter's arrays are updated in place by the compiled kernels
    :func:`~formation_mpc.core.ekf_kernel.ekf_predict` and
    :func:`~formation_mpc.core.ekf_kernel.ekf_correct`, here and in the
    compiled run loop (which takes them from :meth:`arrays`).

    Parameters
    ----------
    model : NoiseModel
        Assumed noise.
    dt : float
        Step length (s).

    Attributes
    ----------
    x : ndarray, shape (n, 4) or None
        Estimates ``[x, y, theta, v]``; None until the first measurement.
    P : ndarray, shape (n, 4, 4) or None
        Error covariances of the estimates.
    """

    def __init__(self, model: NoiseModel, dt: float) -> None:
        self.model = model
        self.dt = float(dt)
        self.R = model.measurement_covariance()
        self.params = np.array([self.dt, model.accel_std**2, model.yaw_rate_std**2])
        """``[dt, accel variance, yaw-rate variance]`` (s, (m/s^2)^2, (rad/s)^2) of
        :func:`~formation_mpc.core.ekf_kernel.ekf_predict`."""
        self.held = np.zeros(1, dtype=np.int64)
        """1 once the filter holds estimates."""
        self._x = np.zeros((0, 4))
        self._P = np.zeros((0, 4, 4))
        self._scratch = np.zeros((3, 4, 4))

    @property
    def x(self) -> np.ndarray | None:
        return self._x if self.held[0] else None

    @property
    def P(self) -> np.ndarray | None:
        return self._P if self.held[0] else None

    def arrays(self, n: int) -> tuple[np.ndarray, ...]:
        """``(x (n, 4), P (n, 4, 4), held (1,), params (3,), R (4, 4), scratch (3, 4, 4))``: what the
        kernels update and read; new (the filter not started) unless they are of ``n`` robots."""
        if self._x.shape[0] != n:
            self._x, self._P = np.zeros((n, 4)), np.zeros((n, 4, 4))
            self.held[0] = 0
        return self._x, self._P, self.held, self.params, self.R, self._scratch

    def predict(self, u: np.ndarray) -> None:
        """Propagate every estimate one step with commanded inputs ``u`` (n, 2).

        ``x <- f(x, u)``, ``P <- F P F^T + B Q_u B^T`` with ``F``, ``B`` the
        Jacobians of :func:`~formation_mpc.world.model.step` at the estimate.
        """
        from formation_mpc.core.ekf_kernel import ekf_predict

        if not self.held[0]:
            raise RuntimeError("Ekf.predict: no estimate yet; call correct with a measurement first")
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (self._x.shape[0], 2):
            raise ValueError(f"Ekf.predict: inputs of shape {u.shape}, expected ({self._x.shape[0]}, 2)")
        ekf_predict(self._x, self._P, u, self.params, self._scratch)

    def correct(self, z: np.ndarray) -> np.ndarray:
        """Fuse measurements ``z`` (n, 4) and return the new estimates (a copy).

        The first call starts the filter at ``z`` with covariance ``R``. The
        heading innovation is wrapped into ``[-pi, pi)``.
        """
        from formation_mpc.core.ekf_kernel import ekf_correct

        z = np.ascontiguousarray(z, dtype=float)
        if z.ndim != 2 or z.shape[1] != 4:
            raise ValueError(f"Ekf.correct: measurements of shape {z.shape}, expected (n, 4)")
        x, P, held, _params, R, scratch = self.arrays(z.shape[0])
        ekf_correct(x, P, held, z, R, scratch)
        return x.copy()


def nees(error: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Normalized estimation error squared ``e^T P^-1 e`` of each row: (n, 4), (n, 4, 4) -> (n,).

    For a consistent filter it is chi-square distributed with 4 degrees of
    freedom (mean 4).
    """
    error = np.asarray(error, dtype=float)
    return np.einsum("ni,ni->n", error, np.linalg.solve(P, error[..., None])[..., 0])


def make_estimator(settings: Settings) -> Ekf | None:
    """The team's filter from ``settings.estimator``, or None when it is not enabled."""
    e = settings.estimator
    if not e.enabled:
        return None
    model = NoiseModel(e.position_std_m, e.heading_std_rad, e.speed_std, e.accel_std, e.yaw_rate_std)
    return Ekf(model, settings.mpc.dt)
