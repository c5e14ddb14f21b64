"""The safety layer's state estimate: measurements fused with the inputs the robots applied.

The safety filter must not act on every jump of a noisy measurement. Each
robot's state is predicted with the plant's own model from the last estimate
and the input the robot applied (odometry), then corrected toward the new
measurement with a fixed gain per component: the steady-state Kalman gain of a
random walk with process variance ``q`` (what actuation noise adds in one
step) and measurement variance ``r``,

    P = (q + sqrt(q^2 + 4 q r)) / 2,   K = P / (P + r),   posterior variance K r.

A component measured without noise gets ``K = 1``: the estimate is the
measurement, so noise-free runs are untouched. A measurement further than
``gate`` standard deviations from the prediction (a robot that stopped, was
pushed, or a model the robot does not follow) resets that robot's estimate to
the measurement.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.sim_kernels import fuse_estimate


def steady_gain(q: float, r: float) -> tuple[float, float]:
    """Steady-state Kalman gain and posterior variance of a scalar random walk.

    Parameters
    ----------
    q : float
        Process variance per step.
    r : float
        Measurement variance.

    Returns
    -------
    gain : float
        In ``[0, 1]``; 1 when ``r = 0``.
    variance : float
        Variance of the estimate after the correction.
    """
    if r <= 0.0:
        return 1.0, 0.0
    prior = 0.5 * (q + np.sqrt(q * q + 4.0 * q * r))
    gain = prior / (prior + r)
    return float(gain), float(gain * r)


class SafetyEstimator:
    """Per-robot fused state estimate (see the module docstring).

    Parameters
    ----------
    noise : NoiseSettings
        Measurement and actuation standard deviations.
    dt : float
        Step (s).
    speed_scale : float
        Speed used to turn heading uncertainty into position uncertainty
        per step (m/s), e.g. the cruise speed.
    gate : float
        Innovation, in measurement standard deviations, beyond which a robot's
        estimate is reset to its measurement (5).
    """

    def __init__(self, noise, dt: float, speed_scale: float, gate: float = 5.0) -> None:
        act = noise.actuation_std * dt  # speed (m/s) and heading (rad) added per step
        floor = 1e-12
        q_v = act**2 + floor
        q_theta = act**2 + floor
        gain_v, var_v = steady_gain(q_v, noise.measurement_speed_std**2)
        gain_t, var_t = steady_gain(q_theta, noise.measurement_heading_std**2)
        # position drifts by the speed and heading errors over one step
        q_p = (dt**2) * (var_v + q_v + (speed_scale**2) * (var_t + q_theta)) + floor
        gain_p, var_p = steady_gain(q_p, noise.measurement_position_std**2)
        self.gain = np.array([gain_p, gain_p, gain_t, gain_v])
        self.std = np.sqrt(np.array([var_p, var_p, var_t, var_v]))
        self.measurement_std = np.array([
            noise.measurement_position_std, noise.measurement_position_std,
            noise.measurement_heading_std, noise.measurement_speed_std,
        ])
        self.gate = gate
        self.dt = dt
        self.exact = bool(np.all(self.gain == 1.0))  # noise-free: the measurement is the state
        scale = np.where(self.measurement_std > 0, self.measurement_std, np.inf)
        self.fusion = (float(dt), self.gain, gate * scale)
        """``(dt, gain, limit)`` of :func:`~formation_mpc.core.sim_kernels.fuse_estimate`."""
        self.estimate: np.ndarray | None = None
        self.held = np.zeros(1, dtype=np.int64)
        """1 once :attr:`estimate` holds an estimate."""

    def arrays(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(estimate (n, 4), held (1,))``: the arrays :func:`fuse_estimate` updates, here and in the
        compiled loop."""
        if self.estimate is None or self.estimate.shape[0] != n:
            self.estimate = np.zeros((n, 4))
            self.held[0] = 0
        return self.estimate, self.held

    def update(self, measured: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The estimate (n, 4) after new ``measured`` states, given the inputs ``applied`` (n, 2) since."""
        if self.exact:
            return measured
        measured = np.ascontiguousarray(measured, dtype=float)
        estimate, held = self.arrays(measured.shape[0])
        fuse_estimate(estimate, held, measured, np.ascontiguousarray(applied, dtype=float), self.fusion)
        return estimate.copy()
