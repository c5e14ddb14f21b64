"""Compiled twins of the small functions a control step calls many times.

:func:`rollout_into` and :func:`linearize_into` are
:func:`formation_mpc.world.model.rollout` and :func:`~formation_mpc.world.model.linearize`
written as scalar loops into caller-owned arrays, which numba compiles (see
:mod:`formation_mpc.core.jit`); :func:`rollout_linearize_into` is the two in one pass (the
re-linearization loop linearizes around every rollout it takes). The readable versions stay the
reference; ``tests/test_fast_path.py`` checks that they agree.
"""

from __future__ import annotations

import math

import numpy as np

from formation_mpc.core.jit import njit_borrowing, njit_inline


@njit_inline
def euler_step(state: tuple, cos_t: float, sin_t: float, u: np.ndarray, k: int, dt: float) -> tuple:
    """The forward-Euler step (eqs. 4-7) from ``state = (x, y, theta, v)`` under ``u[k]``, with
    ``cos_t, sin_t`` the cosine and sine of its heading."""
    px, py, theta, v = state
    return px + v * cos_t * dt, py + v * sin_t * dt, theta + u[k, 1] * dt, v + u[k, 0] * dt


@njit_inline
def _store(out: np.ndarray, k: int, state: tuple) -> None:
    out[k, 0], out[k, 1], out[k, 2], out[k, 3] = state


@njit_inline
def jacobian_stage(k: int, theta: float, v: float, trig: tuple, dt: float, A: np.ndarray,
                    C: np.ndarray) -> None:
    """Stage ``k`` of :func:`linearize_into` around heading ``theta`` and speed ``v``, ``trig = (cos, sin)``
    of ``theta``."""
    cos_t, sin_t = trig
    for i in range(4):
        for j in range(4):
            A[k, i, j] = 1.0 if i == j else 0.0
    A[k, 0, 2] = -v * sin_t * dt
    A[k, 0, 3] = cos_t * dt
    A[k, 1, 2] = v * cos_t * dt
    A[k, 1, 3] = sin_t * dt
    C[k, 0] = v * sin_t * theta * dt
    C[k, 1] = -v * cos_t * theta * dt
    C[k, 2] = 0.0
    C[k, 3] = 0.0


@njit_borrowing
def rollout_into(x0: np.ndarray, u: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Write the states ``x_0 .. x_T`` of the unicycle under inputs ``u`` into ``out``.

    Parameters
    ----------
    x0 : ndarray, shape (4,)
        Start state ``[x, y, theta, v]`` (m, m, rad, m/s).
    u : ndarray, shape (T, 2)
        Inputs ``[a, omega]`` (m/s^2, rad/s).
    dt : float
        Step length (s).
    out : ndarray, shape (T + 1, 4)
        Filled with the forward-Euler states (eqs. 4-7).
    """
    state = (x0[0], x0[1], x0[2], x0[3])
    _store(out, 0, state)
    for k in range(u.shape[0]):
        state = euler_step(state, math.cos(state[2]), math.sin(state[2]), u, k, dt)
        _store(out, k + 1, state)


@njit_borrowing
def linearize_into(x_bar: np.ndarray, dt: float, A: np.ndarray, C: np.ndarray) -> None:
    """Write the Jacobian ``A`` and affine term ``C`` of the unicycle around ``x_bar``.

    The input Jacobian ``B`` does not depend on the linearization point
    (``B[:, 2, 1] = B[:, 3, 0] = dt``), so it is not written here.

    Parameters
    ----------
    x_bar : ndarray, shape (T + 1, 4) or (T, 4)
        Linearization states; the first ``T = A.shape[0]`` rows are used.
    dt : float
        Step length (s).
    A : ndarray, shape (T, 4, 4)
        Filled with ``d step / d x``.
    C : ndarray, shape (T, 4)
        Filled with ``f(x_bar, u_bar) - A x_bar - B u_bar``.
    """
    for k in range(A.shape[0]):
        theta, v = x_bar[k, 2], x_bar[k, 3]
        jacobian_stage(k, theta, v, (math.cos(theta), math.sin(theta)), dt, A, C)


@njit_borrowing
def rollout_linearize_into(x0: np.ndarray, u: np.ndarray, dt: float, out: np.ndarray, A: np.ndarray,
                           C: np.ndarray) -> None:
    """:func:`rollout_into` ``(x0, u, dt, out)`` then :func:`linearize_into` ``(out, dt, A, C)`` in one pass:
    each stage's cosine and sine are computed once, for its step and its Jacobian (the same values)."""
    state = (x0[0], x0[1], x0[2], x0[3])
    _store(out, 0, state)
    for k in range(u.shape[0]):
        trig = (math.cos(state[2]), math.sin(state[2]))
        jacobian_stage(k, state[2], state[3], trig, dt, A, C)
        state = euler_step(state, trig[0], trig[1], u, k, dt)
        _store(out, k + 1, state)


def input_jacobian(horizon: int, dt: float) -> np.ndarray:
    """The constant input Jacobian ``B`` (T, 4, 2) of the unicycle, read-only."""
    B = np.zeros((horizon, 4, 2))
    B[:, 2, 1] = dt
    B[:, 3, 0] = dt
    B.flags.writeable = False
    return B
