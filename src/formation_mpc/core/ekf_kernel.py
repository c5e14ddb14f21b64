"""The team's extended Kalman filter (:class:`formation_mpc.sim.ekf.Ekf`) in compiled code.

Two kernels, the filter's two halves, over every robot of a team in place:

* :func:`ekf_predict`: ``x <- f(x, u)`` (the forward-Euler unicycle,
  :func:`~formation_mpc.core.model_kernels.euler_step`) and
  ``P <- F P F^T + B Q_u B^T``, with ``F`` the Jacobian of the step at the
  estimate (:func:`~formation_mpc.core.model_kernels.jacobian_stage`, the
  controller's linearization: :func:`formation_mpc.world.model.linearize`'s ``A``) and
  ``B Q_u B^T`` the input noise, which reaches the heading and the speed only:
  ``dt^2`` times the yaw-rate and acceleration variances on their diagonal;
* :func:`ekf_correct`: the measurement ``z = x + noise`` fused with gain
  ``K = P S^-1``, ``S = P + R`` (``S`` solved by Gaussian elimination with
  partial pivoting, ``K`` never inverting anything), the heading's innovation
  wrapped into ``[-pi, pi)`` as :func:`formation_mpc.world.model.wrap_angle`
  wraps it, and the covariance in Joseph form
  ``P <- (I - K) P (I - K)^T + K R K^T`` (symmetric and positive definite).

Both are called by :class:`~formation_mpc.sim.ekf.Ekf` and by the compiled
run loop (:mod:`formation_mpc.sim.run_kernel`); the Kalman equations written
out in numpy are their oracle (``tests/test_ekf_kernel.py``). They allocate
nothing: 4 x 4 products go through a caller-owned ``scratch`` (3, 4, 4).
"""

from __future__ import annotations

import numpy as np

from formation_mpc.core.jit import njit_borrowing, njit_inline
from formation_mpc.core.model_kernels import euler_step, jacobian_stage

PREDICT_PARAMS = ("dt", "accel_variance", "yaw_rate_variance")
"""The entries of ``params`` of :func:`ekf_predict`: s, (m/s^2)^2, (rad/s)^2."""


@njit_inline
def _product(a: np.ndarray, b: np.ndarray, out: np.ndarray, b_transposed: bool) -> None:
    """``out = a b`` (or ``a b^T``) of 4 x 4 matrices; ``out`` is neither ``a`` nor ``b``."""
    for r in range(4):
        for c in range(4):
            total = 0.0
            for k in range(4):
                total += a[r, k] * (b[c, k] if b_transposed else b[k, c])
            out[r, c] = total


@njit_borrowing
def ekf_predict(x: np.ndarray, P: np.ndarray, u: np.ndarray, params: np.ndarray, scratch: np.ndarray) -> None:
    """Propagate every robot's estimate one step under its commanded input, in place.

    Parameters
    ----------
    x : ndarray, shape (n, 4)
        Estimates ``[x, y, theta, v]`` (m, m, rad, m/s).
    P : ndarray, shape (n, 4, 4)
        Their error covariances.
    u : ndarray, shape (n, 2)
        The inputs ``[a, omega]`` the robots commanded (m/s^2, rad/s).
    params : ndarray, shape (3,)
        ``[dt, accel_variance, yaw_rate_variance]`` (:data:`PREDICT_PARAMS`).
    scratch : ndarray, shape (3, 4, 4)
        Work space.
    """
    dt, q_a, q_w = params[0], params[1], params[2]
    F, FP = scratch[0], scratch[1]
    jacobian, affine = scratch[0:1], scratch[2, 0:1]  # F as the one stage of a linearization (its C unused)
    for i in range(x.shape[0]):
        theta, v = x[i, 2], x[i, 3]
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        jacobian_stage(0, theta, v, (cos_t, sin_t), dt, jacobian, affine)
        nxt = euler_step((x[i, 0], x[i, 1], theta, v), cos_t, sin_t, u, i, dt)
        x[i, 0], x[i, 1], x[i, 2], x[i, 3] = nxt
        _product(F, P[i], FP, False)
        _product(FP, F, P[i], True)
        P[i, 2, 2] += dt * dt * q_w  # B Q_u B^T: the yaw rate moves the heading, the acceleration the speed
        P[i, 3, 3] += dt * dt * q_a


@njit_inline
def _gain(S: np.ndarray, P: np.ndarray, K: np.ndarray) -> None:
    """``K = P S^-1`` (4 x 4, ``S`` and ``P`` symmetric): ``S X = P`` solved by Gaussian elimination with
    partial pivoting (``S`` is overwritten), then ``K = X^T``."""
    for r in range(4):
        for c in range(4):
            K[r, c] = P[r, c]  # the right-hand sides, as rows of X
    for col in range(4):
        pivot = col
        for r in range(col + 1, 4):
            if abs(S[r, col]) > abs(S[pivot, col]):
                pivot = r
        if pivot != col:
            for c in range(4):
                S[col, c], S[pivot, c] = S[pivot, c], S[col, c]
                K[col, c], K[pivot, c] = K[pivot, c], K[col, c]
        for r in range(col + 1, 4):
            factor = S[r, col] / S[col, col]
            for c in range(col, 4):
                S[r, c] -= factor * S[col, c]
            for c in range(4):
                K[r, c] -= factor * K[col, c]
    for r in range(3, -1, -1):
        for c in range(4):
            total = K[r, c]
            for k in range(r + 1, 4):
                total -= S[r, k] * K[k, c]
            K[r, c] = total / S[r, r]
    for r in range(4):  # X^T
        for c in range(r + 1, 4):
            K[r, c], K[c, r] = K[c, r], K[r, c]


@njit_borrowing
def ekf_correct(x: np.ndarray, P: np.ndarray, held: np.ndarray, z: np.ndarray, R: np.ndarray,
                scratch: np.ndarray) -> None:
    """Fuse every robot's measurement into its estimate, in place.

    Parameters
    ----------
    x, P : ndarray, shapes (n, 4) and (n, 4, 4)
        Estimates and covariances (as :func:`ekf_predict`'s).
    held : ndarray of int, shape (1,)
        1 once ``x`` holds estimates; at 0 the filter starts at ``z`` with
        covariance ``R`` (and ``held`` becomes 1).
    z : ndarray, shape (n, 4)
        The measurements.
    R : ndarray, shape (4, 4)
        The measurement covariance.
    scratch : ndarray, shape (3, 4, 4)
        Work space.
    """
    n = x.shape[0]
    if held[0] == 0:
        for i in range(n):
            for r in range(4):
                x[i, r] = z[i, r]
                for c in range(4):
                    P[i, r, c] = R[r, c]
        held[0] = 1
        return
    S, K, T = scratch[0], scratch[1], scratch[2]
    two_pi = 2.0 * np.pi
    for i in range(n):
        d0, d1, d3 = z[i, 0] - x[i, 0], z[i, 1] - x[i, 1], z[i, 3] - x[i, 3]
        d2 = (z[i, 2] - x[i, 2] + np.pi) % two_pi - np.pi
        for r in range(4):
            for c in range(4):
                S[r, c] = P[i, r, c] + R[r, c]
        _gain(S, P[i], K)
        for r in range(4):
            x[i, r] += K[r, 0] * d0 + K[r, 1] * d1 + K[r, 2] * d2 + K[r, 3] * d3
        # Joseph form: (I - K) P (I - K)^T + K R K^T; S holds I - K, T the products
        for r in range(4):
            for c in range(4):
                S[r, c] = (1.0 if r == c else 0.0) - K[r, c]
        _product(S, P[i], T, False)
        _product(T, S, P[i], True)
        _product(K, R, T, False)
        for r in range(4):
            for c in range(4):
                total = 0.0
                for k in range(4):
                    total += T[r, k] * K[c, k]
                P[i, r, c] += total
