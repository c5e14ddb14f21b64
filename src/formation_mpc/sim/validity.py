"""A run-validity summary, checked from the log: contacts, limit violations, solver fallbacks.

Like the report a shared robot testbed gives after every experiment: a run is
*valid* when no bodies touched, every logged speed and input is within its
bound, and no robot needed a fallback plan. Each limit is checked with a
tolerance of ``1e-9`` (rounding) against the values written to the log:

* speed: ``v_min <= v <= v_max`` of each recorded state (the slow robot's own
  ``v_max``);
* acceleration: ``|a| <= a_max`` of each applied input;
* yaw rate: ``|omega| <= omega_max``;
* yaw-rate change: ``|omega_k - omega_{k-1}| <= domega_max dt`` between
  consecutive applied inputs (the first against 0, the rate before the run).
"""

from __future__ import annotations

import numpy as np

TOLERANCE = 1e-9


def limit_violations(
    states: np.ndarray, inputs: np.ndarray, limits, dt: float, v_max: np.ndarray | None = None
) -> dict[str, int]:
    """Count of logged values beyond each bound (robot-steps).

    Parameters
    ----------
    states : ndarray, shape (S + 1, n, 4)
    inputs : ndarray, shape (S, n, 2)
        Applied inputs ``[a, omega]``.
    limits : LimitSettings
    dt : float
        Step (s).
    v_max : ndarray, shape (n,), optional
        Each robot's own speed limit (m/s); ``limits.v_max`` for all by default.

    Returns
    -------
    dict
        ``speed_violations``, ``acceleration_violations``,
        ``yaw_rate_violations``, ``yaw_rate_change_violations``.
    """
    n = states.shape[1]
    top = np.full(n, limits.v_max) if v_max is None else np.asarray(v_max, dtype=float)
    v = states[:, :, 3]
    a = inputs[:, :, 0]
    w = inputs[:, :, 1]
    dw = np.diff(np.concatenate([np.zeros((1, n)), w]), axis=0) if w.size else w
    return {
        "speed_violations": int(np.sum((v > top[None, :] + TOLERANCE) | (v < limits.v_min - TOLERANCE))),
        "acceleration_violations": int(np.sum(np.abs(a) > limits.a_max + TOLERANCE)),
        "yaw_rate_violations": int(np.sum(np.abs(w) > limits.omega_max + TOLERANCE)),
        "yaw_rate_change_violations": int(np.sum(np.abs(dw) > limits.domega_max * dt + TOLERANCE)),
    }


def validity_summary(contact_steps: int, violations: dict[str, int], fallbacks: int) -> dict[str, object]:
    """The summary's flat fields: ``valid`` plus its reasons (see the module docstring)."""
    valid = contact_steps == 0 and fallbacks == 0 and not any(violations.values())
    return {"valid": bool(valid), **violations, "solver_fallbacks": int(fallbacks)}
