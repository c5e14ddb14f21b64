"""The safety filter: the last layer between the controllers and the plant.

The filter keeps the team inside a *braking-safe set* ``S``, the discrete-time
control barrier of a backup policy (see docs/safety.md):

* backup policy ``B``: every robot brakes at up to ``a_max`` to rest
  (``a = clip(-v / dt, -a_max, a_max)``) while its yaw rate returns to 0 at
  the yaw-acceleration bound (``omega -> 0`` by ``domega_max dt`` a step);
* ``h(x) = min`` over the rollout of ``B`` from ``x`` (forward Euler, the
  plant's own model), over every pair ``(i, j)`` and every step *segment*
  (Euler moves each robot on a straight segment within a step, so the exact
  minimum of the pair distance on it is closed form), of
  ``||p_i - p_j|| - (r_i + r_j + margin)``; racks and the arena's walls the
  same way with ``r_i + margin``;
* ``S = {x : h(x) >= 0}``.

``S`` is invariant under ``B``: the rollout of ``B`` from ``x_{k+1} = f(x_k,
B(x_k))`` is the tail of the rollout from ``x_k``. So if the filter only ever
applies inputs whose next state is in ``S``, braking is always available and
the bodies keep their clearance, whatever the controllers asked for.

Each step the filter applies the controllers' inputs ``u`` when ``f(x, u)`` is
in ``S`` (no intervention; this is the common case), and otherwise the
smallest change along the way to braking it can find: the robots of the
violated pairs (grown until braking them is enough) get
``u_B + lambda (u - u_B)`` with the largest ``lambda`` in ``[0, 1]`` found by
bisection. Blends of inputs within the bounds (box and yaw-rate change) stay
within them. When even the team braking cannot keep ``h >= 0`` (a state
outside ``S``, from noise or a robot that stopped faster than ``a_max``), the
filter applies the candidate with the largest ``h`` and counts the step as
infeasible.

Pure numerics: arrays in, arrays out. The kernels compile with numba when it
is installed (:func:`formation_mpc.core.jit.njit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.core.jit import njit

@njit
def braking_inputs(x: np.ndarray, u_prev: np.ndarray, a_max: float, domega_step: float, dt: float) -> np.ndarray:
    """The backup policy's inputs (n, 2): brake at up to ``a_max``, yaw rate toward 0 by ``domega_step``.

    Parameters
    ----------
    x : ndarray, shape (n, 4)
        States ``[x, y, theta, v]``.
    u_prev : ndarray, shape (n, 2)
        Inputs applied the step before (the yaw-rate change is bounded from them).
    a_max : float
        Largest deceleration (m/s^2).
    domega_step : float
        Largest yaw-rate change in one step (rad/s).
    dt : float
        Step (s).
    """
    n = x.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        out[i, 0] = min(max(-x[i, 3] / dt, -a_max), a_max)
        out[i, 1] = _toward_zero(u_prev[i, 1], domega_step)
    return out


@njit
def _toward_zero(w: float, step: float) -> float:
    if w > step:
        return w - step
    if w < -step:
        return w + step
    return 0.0


@njit
def _segment_pair_distance(ax, ay, bx, by, cx, cy, dx, dy) -> float:
    """Smallest distance between two points moving at constant velocity from (a, c) to (b, d)."""
    r0x, r0y = ax - cx, ay - cy
    ex, ey = (bx - dx) - r0x, (by - dy) - r0y
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = min(max(-(r0x * ex + r0y * ey) / ee, 0.0), 1.0)
    return np.hypot(r0x + s * ex, r0y + s * ey)


@njit
def _point_rect_distance(px, py, rect) -> float:
    dx = max(max(rect[0] - px, px - rect[2]), 0.0)
    dy = max(max(rect[1] - py, py - rect[3]), 0.0)
    return np.hypot(dx, dy)


@njit
def _point_segment_distance(px, py, ax, ay, bx, by) -> float:
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = min(max(((px - ax) * ex + (py - ay) * ey) / ee, 0.0), 1.0)
    return np.hypot(ax + s * ex - px, ay + s * ey - py)


@njit
def _clip_edge(p, q, t0, t1):
    if p == 0.0:
        return t0, t1, q >= 0.0
    r = q / p
    if p < 0.0:
        t0 = max(t0, r)
    else:
        t1 = min(t1, r)
    return t0, t1, t0 <= t1


@njit
def segment_rect_distance(ax, ay, bx, by, rect) -> float:
    """Exact distance (m) between the segment a-b and an axis-aligned rectangle ``x0, y0, x1, y1``."""
    dx, dy = bx - ax, by - ay
    t0, t1, ok = _clip_edge(-dx, ax - rect[0], 0.0, 1.0)
    if ok:
        t0, t1, ok = _clip_edge(dx, rect[2] - ax, t0, t1)
    if ok:
        t0, t1, ok = _clip_edge(-dy, ay - rect[1], t0, t1)
    if ok:
        t0, t1, ok = _clip_edge(dy, rect[3] - ay, t0, t1)
    if ok:
        return 0.0
    best = min(_point_rect_distance(ax, ay, rect), _point_rect_distance(bx, by, rect))
    for cx, cy in ((rect[0], rect[1]), (rect[2], rect[1]), (rect[0], rect[3]), (rect[2], rect[3])):
        best = min(best, _point_segment_distance(cx, cy, ax, ay, bx, by))
    return best


@njit
def barriers(
    x: np.ndarray,
    omega: np.ndarray,
    keep: np.ndarray,
    racks: np.ndarray,
    rack_keep: np.ndarray,
    arena: np.ndarray,
    a_max: float,
    domega_step: float,
    dt: float,
    pair_h: np.ndarray,
    robot_h: np.ndarray,
) -> None:
    """Each pair's and each robot's barrier along the team's braking rollout (m), in place.

    Parameters
    ----------
    x : ndarray, shape (n, 4)
        States the rollout starts from.
    omega : ndarray, shape (n,)
        Yaw rates applied the step before ``x`` (rad/s).
    keep : ndarray, shape (n, n)
        Centre distance each pair keeps (m).
    racks : ndarray, shape (m, 4)
        Rectangles ``x0, y0, x1, y1`` (m).
    rack_keep : ndarray, shape (n,)
        Distance each robot's centre keeps from racks and walls (m).
    arena : ndarray, shape (4,) or (0,)
        The arena's bounds, or empty for none.
    a_max, domega_step, dt : float
        Braking deceleration (m/s^2), yaw-rate change per step (rad/s), step (s).
    pair_h : ndarray, shape (n (n - 1) / 2,)
        Filled with ``min ||p_i - p_j|| - keep_ij`` over the rollout, pairs in
        the order ``(0, 1), (0, 2), ..., (n - 2, n - 1)``.
    robot_h : ndarray, shape (n,)
        Filled with each robot's smallest clearance beyond ``rack_keep`` from
        racks and walls (``inf`` without either).
    """
    n = x.shape[0]
    px = x[:, 0].copy()
    py = x[:, 1].copy()
    th = x[:, 2].copy()
    v = x[:, 3].copy()
    w = omega.copy()
    qx = np.empty(n)
    qy = np.empty(n)
    pair_h[:] = np.inf
    robot_h[:] = np.inf
    has_arena = arena.shape[0] == 4
    for _ in range(100_000):
        moving = False
        for i in range(n):
            qx[i] = px[i] + v[i] * np.cos(th[i]) * dt
            qy[i] = py[i] + v[i] * np.sin(th[i]) * dt
            if v[i] != 0.0:
                moving = True
        p = 0
        for i in range(n):
            for j in range(i + 1, n):
                h = _segment_pair_distance(px[i], py[i], qx[i], qy[i], px[j], py[j], qx[j], qy[j])
                pair_h[p] = min(pair_h[p], h - keep[i, j])
                p += 1
            for k in range(racks.shape[0]):
                h = segment_rect_distance(px[i], py[i], qx[i], qy[i], racks[k]) - rack_keep[i]
                robot_h[i] = min(robot_h[i], h)
            if has_arena:
                for ex, ey in ((px[i], py[i]), (qx[i], qy[i])):
                    wall = min(min(ex - arena[0], arena[2] - ex), min(ey - arena[1], arena[3] - ey))
                    robot_h[i] = min(robot_h[i], wall - rack_keep[i])
        if not moving:
            break
        for i in range(n):
            w[i] = _toward_zero(w[i], domega_step)
            th[i] += w[i] * dt
            v[i] += min(max(-v[i] / dt, -a_max), a_max) * dt
            px[i] = qx[i]
            py[i] = qy[i]


@njit
def _next_states(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i, 0] = x[i, 0] + x[i, 3] * np.cos(x[i, 2]) * dt
        out[i, 1] = x[i, 1] + x[i, 3] * np.sin(x[i, 2]) * dt
        out[i, 2] = x[i, 2] + u[i, 1] * dt
        out[i, 3] = x[i, 3] + u[i, 0] * dt
    return out


@njit
def next_barriers(x, u, keep, racks, rack_keep, arena, a_max, domega_step, dt) -> np.ndarray:
    """``h`` of the state after applying ``u`` (n, 2) in ``x`` (n, 4): pair rows, then robot rows (m)."""
    n = x.shape[0]
    pairs = n * (n - 1) // 2
    h = np.empty(pairs + n)
    pair_h = np.empty(pairs)
    robot_h = np.empty(n)
    barriers(_next_states(x, u, dt), u[:, 1].copy(), keep, racks, rack_keep, arena, a_max, domega_step, dt,
             pair_h, robot_h)
    h[:pairs] = pair_h
    h[pairs:] = robot_h
    return h


@njit
def barrier_jacobian(x, u, keep, racks, rack_keep, arena, a_max, domega_step, dt, step_a, step_w):
    """``h`` after ``u`` and its forward-difference Jacobian in ``u`` (rows of ``h``, ``2 n`` columns).

    Column ``2 i`` is robot ``i``'s acceleration (perturbed by ``step_a``
    m/s^2), column ``2 i + 1`` its yaw rate (``step_w`` rad/s).
    """
    n = x.shape[0]
    h0 = next_barriers(x, u, keep, racks, rack_keep, arena, a_max, domega_step, dt)
    jac = np.zeros((h0.shape[0], 2 * n))
    for i in range(n):
        for c in range(2):
            du = step_a if c == 0 else step_w
            moved = u.copy()
            moved[i, c] += du
            h1 = next_barriers(x, moved, keep, racks, rack_keep, arena, a_max, domega_step, dt)
            for r in range(h0.shape[0]):
                d = h1[r] - h0[r]
                if np.isfinite(d):
                    jac[r, 2 * i + c] = d / du
    return h0, jac


@dataclass(frozen=True)
class SafetyFilter:
    """The team's safety filter with its geometry and bounds.

    Attributes
    ----------
    keep : ndarray, shape (n, n)
        Centre distance every pair keeps (m): ``r_i + r_j + margin``.
    racks : ndarray, shape (m, 4)
        Static rectangles ``x0, y0, x1, y1`` (m); empty for none.
    rack_keep : ndarray, shape (n,)
        Distance each centre keeps from racks and walls (m): ``r_i + margin``.
    arena : ndarray, shape (4,) or (0,)
        Arena bounds ``x0, y0, x1, y1`` (m), or empty.
    limits : tuple of float
        ``v_min, v_max, a_max, omega_max`` (m/s, m/s, m/s^2, rad/s).
    domega_step : float
        Largest yaw-rate change in one step (rad/s).
    dt : float
        Step (s).
    sqp_iterations : int
        Re-linearizations of the QP before falling back to the braking blend (3).
    bisections : int
        Bisection steps on the braking blend factor (12).
    """

    keep: np.ndarray
    racks: np.ndarray
    rack_keep: np.ndarray
    arena: np.ndarray
    limits: tuple[float, float, float, float]
    domega_step: float
    dt: float
    sqp_iterations: int = 3
    bisections: int = 12

    @property
    def a_max(self) -> float:
        """Braking deceleration of the backup policy (m/s^2)."""
        return self.limits[2]

    def _geometry(self) -> tuple:
        return self.keep, self.racks, self.rack_keep, self.arena, self.a_max, self.domega_step, self.dt

    def barriers_after(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``h`` rows (pairs, then robots against racks and walls) of ``f(x, u)`` (m)."""
        return next_barriers(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float),
                             *self._geometry())

    def barrier(self, x: np.ndarray, omega: np.ndarray) -> float:
        """``h(x)``: the smallest clearance beyond the keep-out along the braking rollout from ``x`` (m)."""
        n = x.shape[0]
        pair_h, robot_h = np.empty(n * (n - 1) // 2), np.empty(n)
        barriers(np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(omega, dtype=float),
                 *self._geometry(), pair_h, robot_h)
        return float(min(np.min(pair_h), np.min(robot_h)))

    def input_bounds(self, x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (n, 2) on ``[a, omega]``: box, speed after one step, yaw-rate change."""
        v_min, v_max, a_max, w_max = self.limits
        v = x[:, 3]
        lo_a = np.maximum(-a_max, (v_min - v) / self.dt)
        hi_a = np.maximum(np.minimum(a_max, (v_max - v) / self.dt), lo_a)
        lo_w = np.maximum(-w_max, u_prev[:, 1] - self.domega_step)
        hi_w = np.maximum(np.minimum(w_max, u_prev[:, 1] + self.domega_step), lo_w)
        return np.column_stack([lo_a, lo_w]), np.column_stack([hi_a, hi_w])

    def apply(self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Safe inputs for states ``x`` (n, 4), given the asked ``u_nom`` and last applied ``u_prev`` (n, 2).

        Returns
        -------
        u : ndarray, shape (n, 2)
            Inputs to apply; ``u_nom`` itself when it is safe.
        h : float
            ``h`` of the next state under ``u`` (m).
        infeasible : bool
            True when no candidate kept ``h >= 0``.
        """
        x = np.ascontiguousarray(x, dtype=float)
        u_nom = np.ascontiguousarray(u_nom, dtype=float)
        h = self.barriers_after(x, u_nom)
        if np.min(h) >= 0.0:
            return u_nom, float(np.min(h)), False
        u = self._sqp(x, u_nom, np.ascontiguousarray(u_prev, dtype=float))
        if u is not None:
            return u, float(np.min(self.barriers_after(x, u))), False
        return self._braking_blend(x, u_nom, np.ascontiguousarray(u_prev, dtype=float))

    def _sqp(self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """The QP: least weighted change of ``u_nom`` keeping every linearized ``h`` row >= 0, re-linearized."""
        import daqp

        n = x.shape[0]
        lo, hi = self.input_bounds(x, u_prev)
        lo, hi = lo.ravel(), hi.ravel()
        scale = np.tile([1.0 / self.limits[2], 1.0 / self.limits[3]], n)
        hessian = np.diag(scale**2)
        target = u_nom.ravel()
        u = np.clip(target, lo, hi)
        for _ in range(self.sqp_iterations):
            h0, jac = barrier_jacobian(x, u.reshape(n, 2), *self._geometry(), 1e-4 * self.limits[2],
                                       1e-4 * self.limits[3])
            if np.min(h0) >= 0.0:
                return u.reshape(n, 2)
            rows = np.flatnonzero(h0 < 0.02)
            # variables: the change d from u; cost |W (u + d - target)|^2
            f = hessian @ (u - target)
            a = -jac[rows]
            upper = np.concatenate([hi - u, h0[rows] - 1e-4])
            lower = np.concatenate([lo - u, np.full(rows.size, -1e30)])
            d, _fval, exitflag, _info = daqp.solve(hessian, f, a, upper, lower)
            if exitflag < 1:
                return None
            u = np.clip(u + np.asarray(d), lo, hi)
            if np.min(self.barriers_after(x, u.reshape(n, 2))) >= 0.0:
                return u.reshape(n, 2)
        return None

    def _braking_blend(self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """The last resort: the robots of violated rows toward braking, by the largest safe blend factor."""
        n = x.shape[0]
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        u_brake = braking_inputs(x, u_prev, self.a_max, self.domega_step, self.dt)
        members = np.zeros(n, dtype=bool)
        h = self.barriers_after(x, u_nom)
        best_u, best_h = u_nom, float(np.min(h))
        while True:
            worst = int(np.argmin(h))
            grow = pairs[worst] if worst < len(pairs) else (worst - len(pairs),)
            if all(members[r] for r in grow):
                if members.all():
                    break
                members[:] = True
            members[list(grow)] = True
            u = np.where(members[:, None], u_brake, u_nom)
            h = self.barriers_after(x, u)
            if np.min(h) > best_h:
                best_u, best_h = u, float(np.min(h))
            if best_h >= 0.0:
                break
        if best_h < 0.0:
            return best_u, best_h, True
        lo, hi = 0.0, 1.0
        for _ in range(self.bisections):
            mid = 0.5 * (lo + hi)
            u = np.where(members[:, None], u_brake + mid * (u_nom - u_brake), u_nom)
            h_mid = float(np.min(self.barriers_after(x, u)))
            if h_mid >= 0.0:
                lo, best_h = mid, h_mid
            else:
                hi = mid
        return np.where(members[:, None], u_brake + lo * (u_nom - u_brake), u_nom), best_h, False
