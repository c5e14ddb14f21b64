"""The all-pairs safety filter: the test oracle of the neighbour-list, clustered runtime filter.

Every pair of the team is a row; the Jacobian is dense (rows x 2 n), each
column from the whole team's rows recomputed with one input stepped; the QP is
one dense DAQP problem over all 2 n inputs, solved through DAQP's Python API.
This is the filter as it stood before the cutoff, the sparse Jacobian and the
clusters (sim/safety_filter.py), written to be read, not to be fast. It shares
with the runtime the per-row numerics (tracks, segment distances), which
tests/test_safety_filter.py checks against dense sampling and the plant model,
and the braking blend, which differs only in the pairs it is given.
"""

from __future__ import annotations

import daqp
import numpy as np

from formation_mpc.sim.neighbours import all_pairs
from formation_mpc.sim.safety_filter import (
    JACOBIAN_STEP,
    SafetyFilter,
    braking_blend,
    braking_inputs,
    next_rows,
)


def rows(f: SafetyFilter, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair's row, then every robot's, and their floors (m)."""
    return next_rows(x, np.ascontiguousarray(u, dtype=float), u_prev, f.geo, all_pairs(x.shape[0]), np.inf)


def dense_jacobian(f: SafetyFilter, x, u, u_prev) -> tuple[np.ndarray, np.ndarray]:
    """Rows after ``u`` and their forward-difference Jacobian (rows, 2 n), the whole team per column."""
    n = x.shape[0]
    h0 = rows(f, x, u, u_prev)[0]
    jac = np.zeros((h0.shape[0], 2 * n))
    for i in range(n):
        for c in range(2):
            du = JACOBIAN_STEP * f.limits[2 if c == 0 else 3]
            moved = u.copy()
            moved[i, c] += du
            with np.errstate(invalid="ignore"):  # inf - inf: a row without racks or walls
                d = rows(f, x, moved, u_prev)[0] - h0
            ok = np.isfinite(d)
            jac[ok, 2 * i + c] = d[ok] / du
    return h0, jac


def input_bounds(f: SafetyFilter, x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (2 n,) on the inputs: box, speed after one step, yaw-rate change."""
    v_min, v_max, a_max, w_max = f.limits
    v = x[:, 3]
    lo_a = np.maximum(-a_max, (v_min - v) / f.dt)
    hi_a = np.maximum(np.minimum(a_max, (v_max - v) / f.dt), lo_a)
    lo_w = np.maximum(-w_max, u_prev[:, 1] - f.domega_step)
    hi_w = np.maximum(np.minimum(w_max, u_prev[:, 1] + f.domega_step), lo_w)
    return np.column_stack([lo_a, lo_w]).ravel(), np.column_stack([hi_a, hi_w]).ravel()


def robots_of(n: int, row: int) -> tuple[int, ...]:
    """The robots of a row: a pair's two, or one (rows past the pairs)."""
    pairs = n * (n - 1) // 2
    return tuple(all_pairs(n)[row]) if row < pairs else (row - pairs,)


def apply(f: SafetyFilter, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """The inputs the all-pairs filter applies (n, 2)."""
    x, u_nom, u_prev = (np.ascontiguousarray(a, dtype=float) for a in (x, u_nom, u_prev))
    h, floor = rows(f, x, u_nom, u_prev)
    doom = -max(f.fault_slack, 1e-3)
    if np.all(floor >= doom) and np.min(h - floor) >= 0.0:
        return u_nom
    doomed = floor < doom
    n = x.shape[0]
    if np.any(doomed):
        robots = sorted({r for row in np.flatnonzero(doomed) for r in robots_of(n, row)})
        u_nom = u_nom.copy()
        u_nom[robots] = braking_inputs(x, u_prev, f.a_max, f.domega_step, f.dt)[robots]
        floor = np.where(doomed, -np.inf, floor)
        if np.min(rows(f, x, u_nom, u_prev)[0] - floor) >= 0.0:
            return u_nom
    u = sqp(f, x, u_nom, u_prev, floor)
    return u if u is not None else blend(f, x, u_nom, u_prev, floor)


def sqp(f: SafetyFilter, x, u_nom, u_prev, floor) -> np.ndarray | None:
    """One dense QP over the whole team per linearization, up to ``f.sqp_iterations``."""
    n = x.shape[0]
    lo, hi = input_bounds(f, x, u_prev)
    hessian = np.diag(np.tile([1.0 / f.limits[2], 1.0 / f.limits[3]], n) ** 2)
    target = u_nom.ravel()
    u = np.clip(target, lo, hi)
    for _ in range(f.sqp_iterations):
        h0, jac = dense_jacobian(f, x, u.reshape(n, 2), u_prev)
        h0 = h0 - floor
        if np.min(h0) >= 0.0:
            return u.reshape(n, 2)
        active = np.flatnonzero(h0 < 0.02)
        upper = np.concatenate([hi - u, h0[active] - 1e-4])
        lower = np.concatenate([lo - u, np.full(active.size, -1e30)])
        d, _fval, exitflag, _info = daqp.solve(hessian, hessian @ (u - target), -jac[active], upper, lower)
        if exitflag < 1:
            return None
        u = np.clip(u + np.asarray(d), lo, hi)
        if np.min(rows(f, x, u.reshape(n, 2), u_prev)[0] - floor) >= 0.0:
            return u.reshape(n, 2)
    return None


def blend(f: SafetyFilter, x, u_nom, u_prev, floor) -> np.ndarray:
    """The braking blend (the runtime's own, which only the pair list feeds) over every pair."""
    return braking_blend(x, u_nom, u_prev, f.geo, all_pairs(x.shape[0]), floor, f.bisections)[0]
