"""Unicycle kinematics: forward-Euler step and its linearization (paper eqs. 1-7, 14).

State ``x = [x, y, theta, v]`` (m, m, rad, m/s); input ``u = [a, omega]``
(m/s^2, rad/s).
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped into ``[-pi, pi)`` (rad)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One forward-Euler step of the unicycle (eqs. 4-7).

    Parameters
    ----------
    x : ndarray, shape (..., 4)
        States.
    u : ndarray, shape (..., 2)
        Inputs.
    dt : float
        Step length (s).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape[-1] != 4 or u.shape[-1] != 2:
        raise ValueError(f"expected states (...,4) and inputs (...,2), got {x.shape} and {u.shape}")
    theta, v = x[..., 2], x[..., 3]
    same = x.shape[:-1] == u.shape[:-1]
    out = np.empty(x.shape if same else np.broadcast_shapes(x.shape, u.shape[:-1] + (4,)))
    out[..., 0] = x[..., 0] + v * np.cos(theta) * dt
    out[..., 1] = x[..., 1] + v * np.sin(theta) * dt
    out[..., 2] = theta + u[..., 1] * dt
    out[..., 3] = v + u[..., 0] * dt
    return out


def rollout(x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """States ``x_0 .. x_T`` of the nonlinear model under inputs ``u`` (T, 2)."""
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"expected inputs (T, 2), got {u.shape}")
    states = np.empty((u.shape[0] + 1, 4))
    states[0] = x0
    cos, sin = np.cos, np.sin
    for k in range(u.shape[0]):
        # step(states[k], u[k], dt) on numpy scalars: the same operations, the same bits, a third the time
        x, y, theta, v = states[k]
        a, omega = u[k]
        states[k + 1] = (x + v * cos(theta) * dt, y + v * sin(theta) * dt, theta + omega * dt, v + a * dt)
    return states


def linearize(
    x_bar: np.ndarray, u_bar: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jacobians and affine term of :func:`step` around ``(x_bar, u_bar)``.

    The first-order model ``x' = A x + B u + C`` equals the nonlinear step at
    the linearization point, so ``C = f(x_bar, u_bar) - A x_bar - B u_bar``
    (the paper writes ``C = 0``, which is wrong away from the origin).

    Parameters
    ----------
    x_bar : ndarray, shape (T, 4)
        Linearization states.
    u_bar : ndarray, shape (T, 2)
        Linearization inputs.
    dt : float
        Step length (s).

    Returns
    -------
    A : ndarray, shape (T, 4, 4)
    B : ndarray, shape (T, 4, 2)
    C : ndarray, shape (T, 4)
    """
    x_bar = np.atleast_2d(np.asarray(x_bar, dtype=float))
    u_bar = np.atleast_2d(np.asarray(u_bar, dtype=float))
    horizon = x_bar.shape[0]
    theta, v = x_bar[:, 2], x_bar[:, 3]
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    A = np.broadcast_to(np.eye(4), (horizon, 4, 4)).copy()
    A[:, 0, 2] = -v * sin_t * dt
    A[:, 0, 3] = cos_t * dt
    A[:, 1, 2] = v * cos_t * dt
    A[:, 1, 3] = sin_t * dt
    B = np.zeros((horizon, 4, 2))
    B[:, 2, 1] = dt
    B[:, 3, 0] = dt
    # f(x_bar, u_bar) - A x_bar - B u_bar, in closed form
    C = np.zeros((horizon, 4))
    C[:, 0] = v * sin_t * theta * dt
    C[:, 1] = -v * cos_t * theta * dt
    return A, B, C
