"""Random but well-posed MPC problems for the backend tests.

The dynamics are a unicycle linearized about a random nominal trajectory, the
state terms track a target trajectory near it, and the bounds are the paper's.
Holding ``a = 0`` and ``omega = u_prev[1]`` is always feasible, so every
problem this module makes has a solution.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.qp.problem import INPUT_SIZE, STATE_SIZE, Bounds, MpcProblem, StateTerms


def unicycle_jacobians(theta: float, v: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward-Euler unicycle linearized at heading ``theta`` and speed ``v``.

    Parameters
    ----------
    theta : float
        Heading of the linearization point (rad).
    v : float
        Speed of the linearization point (m/s).
    dt : float
        Step length (s).

    Returns
    -------
    A : ndarray, shape (4, 4)
        State Jacobian for the state ``[x, y, theta, v]``.
    B : ndarray, shape (4, 2)
        Input Jacobian for the input ``[a, omega]``.
    """
    a_mat = np.eye(STATE_SIZE)
    a_mat[0, 2] = -v * np.sin(theta) * dt
    a_mat[0, 3] = np.cos(theta) * dt
    a_mat[1, 2] = v * np.cos(theta) * dt
    a_mat[1, 3] = np.sin(theta) * dt
    b_mat = np.zeros((STATE_SIZE, INPUT_SIZE))
    b_mat[2, 1] = dt
    b_mat[3, 0] = dt
    return a_mat, b_mat


def random_problem(rng: np.random.Generator, horizon: int = 5) -> MpcProblem:
    """Make a random, feasible MPC problem.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (seed it for reproducible problems).
    horizon : int, optional
        Number of inputs ``T`` (default 5).

    Returns
    -------
    MpcProblem
        Bounds ``a_max = 5``, ``omega_max = 2.09``, ``v`` in ``[0, 5]`` and
        ``domega_step_max = 0.25``; ``x0`` has a speed in ``[0.5, 3]``; the
        state terms are the four identity rows plus two random rows per step,
        all with positive weights.
    """
    dt = 0.1
    bounds = Bounds(a_max=5.0, omega_max=2.09, v_min=0.0, v_max=5.0, domega_step_max=0.25)
    x0 = np.array(
        [
            rng.uniform(-5.0, 5.0),
            rng.uniform(-5.0, 5.0),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(0.5, 3.0),
        ]
    )
    u_prev = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)])

    # Linearize about a random nominal trajectory near x0.
    thetas = x0[2] + np.cumsum(rng.uniform(-0.1, 0.1, horizon))
    speeds = np.clip(x0[3] + np.cumsum(rng.uniform(-0.1, 0.1, horizon)), 0.5, 3.0)
    a_stack = np.empty((horizon, STATE_SIZE, STATE_SIZE))
    b_stack = np.empty((horizon, STATE_SIZE, INPUT_SIZE))
    for k in range(horizon):
        a_stack[k], b_stack[k] = unicycle_jacobians(thetas[k], speeds[k], dt)
    c_stack = rng.uniform(-0.01, 0.01, (horizon, STATE_SIZE))

    # Track a target trajectory that drifts away from where the robot is heading.
    n_random_rows = 2
    identity_rows = np.broadcast_to(np.eye(STATE_SIZE), (horizon, STATE_SIZE, STATE_SIZE))
    random_rows = rng.normal(size=(horizon, n_random_rows, STATE_SIZE))
    rows = np.concatenate([identity_rows, random_rows], axis=1)
    steps = np.arange(1, horizon + 1)
    nominal = np.column_stack(
        [
            x0[0] + steps * dt * x0[3] * np.cos(x0[2]),
            x0[1] + steps * dt * x0[3] * np.sin(x0[2]),
            x0[2] + steps * dt * u_prev[1],
            np.full(horizon, x0[3]),
        ]
    )
    identity_targets = nominal + rng.normal(scale=0.2, size=nominal.shape)
    random_targets = np.einsum("kjs,ks->kj", random_rows, nominal) + rng.normal(
        scale=0.2, size=(horizon, n_random_rows)
    )
    targets = np.concatenate([identity_targets, random_targets], axis=1)
    weights = rng.uniform(0.5, 5.0, targets.shape)

    return MpcProblem(
        x0=x0,
        A=a_stack,
        B=b_stack,
        C=c_stack,
        state_terms=StateTerms(rows=rows, targets=targets, weights=weights),
        r=rng.uniform(0.1, 1.0, INPUT_SIZE),
        rd=rng.uniform(0.1, 1.0, INPUT_SIZE),
        u_prev=u_prev,
        bounds=bounds,
        u_guess=np.zeros((horizon, INPUT_SIZE)),
    )


def dense_backend(fast: bool | None = None):  # noqa: ANN201 - DenseBackend or ReferenceBackend
    """The compiled dense backend, or (``fast=False``) its readable twin, qp/reference.py's backend."""
    if fast is False:
        from formation_mpc.qp.reference import ReferenceBackend

        return ReferenceBackend()
    from formation_mpc.qp.dense import DenseBackend

    return DenseBackend()
