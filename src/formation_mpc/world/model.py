"""Unicycle kinematics: forward-Euler step and its linearization (paper eqs. 1-7, 14).

State ``x = [x, y, theta, v]`` (m, m, rad, m/s); input ``u = [a, omega]``
(m/s^2, rad/s).
"""

from __future__ import annotations

import numpy as np

from formation_mpc.world.memo import pure_cache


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


@pure_cache(maxsize=8)
def rollouts_at_rest(x0: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """Each robot's :func:`rollout` under zero inputs over ``horizon`` steps: (n, T + 1, 4) from x0 (n, 4).

    The same bits as ``rollout(x0[i], np.zeros((horizon, 2)), dt)`` for each
    robot, in a few array operations for the team: with no input the heading
    and the speed after the first step are ``theta + 0 dt`` and ``v + 0 dt``
    at every later step, so each later step adds the same ``v cos(theta) dt``
    and ``v sin(theta) dt``, and the positions are the running sums of those
    additions, taken in the loop's order (``np.cumsum``).
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1, 4)
    n = x0.shape[0]
    out = np.empty((n, horizon + 1, 4))
    out[:, 0] = x0
    if horizon == 0:
        return out
    zero = 0.0 * dt  # the zero input's omega dt and a dt
    theta = np.stack([x0[:, 2], x0[:, 2] + zero])  # (2, n): the heading at step 0, then at every later one
    speed = np.stack([x0[:, 3], x0[:, 3] + zero])
    moves = np.empty((n, horizon + 1, 2))
    moves[:, 0] = x0[:, :2]
    cos, sin = speed * np.cos(theta) * dt, speed * np.sin(theta) * dt
    moves[:, 1, 0], moves[:, 1, 1] = cos[0], sin[0]
    moves[:, 2:, 0] = cos[1][:, None]
    moves[:, 2:, 1] = sin[1][:, None]
    np.cumsum(moves, axis=1, out=out[:, :, :2])
    out[:, 1:, 2] = theta[1][:, None]
    out[:, 1:, 3] = speed[1][:, None]
    return out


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
