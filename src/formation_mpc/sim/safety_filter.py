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

Every pair is checked four ways, each robot either on its track from
``f(x_i, u_i)`` or, should it brake this very step without the others
knowing (a fault), from ``f(x_i, B_i)``; the three ways with a braking robot
may use up the margin (``fault_slack``), never the bodies. A row that no input
can bring to ``h >= 0`` (the whole team braking now still enters the keep-out:
noise, a robot that stopped faster than ``a_max``) gets a *floor*, the value
braking would reach: the clearance may shrink no further. Braking the whole
team meets every floor, so the filter always has an answer; a row whose floor
is below ``-fault_slack`` (contact even braking) makes its robots brake at
once.

Each step: the controllers' inputs pass unchanged when every row is at or
above its floor (one compiled call; the common case). Otherwise a QP finds the
least change, weighted by the bounds, that keeps every linearized row above
its floor within the input bounds (box, speed after the step, yaw-rate
change), solved with DAQP and re-linearized up to three times; if that fails,
the robots of the violated rows are blended toward braking,
``u_B + lambda (u - u_B)``, with the largest ``lambda`` in ``[0, 1]`` found by
bisection (``lambda = 0``, the team braking, always meets the floors).

Pure numerics: arrays in, arrays out. The kernels compile with numba when it
is installed (:func:`formation_mpc.core.jit.njit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.core.jit import njit


@njit
def braking_inputs(
    x: np.ndarray, u_prev: np.ndarray, a_max: float, domega_step: float, dt: float
) -> np.ndarray:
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
def rest_steps(x: np.ndarray, a_max: float, dt: float) -> int:
    """Steps until every robot of ``x`` (n, 4) is at rest under braking at ``a_max``, plus one."""
    worst = 0.0
    for i in range(x.shape[0]):
        worst = max(worst, abs(x[i, 3]))
    return int(np.ceil(worst / (a_max * dt) - 1e-9)) + 1


@njit
def braking_track(
    x: np.ndarray, omega: np.ndarray, a_max: float, domega_step: float, dt: float, steps: int
) -> np.ndarray:
    """Positions (steps + 1, n, 2) of every robot braking from ``x`` (n, 4), last yaw rates ``omega`` (n,).

    The plant's forward-Euler model under the backup policy; a robot at rest stays.
    """
    n = x.shape[0]
    track = np.empty((steps + 1, n, 2))
    for i in range(n):
        px, py, th, v, w = x[i, 0], x[i, 1], x[i, 2], x[i, 3], omega[i]
        track[0, i, 0] = px
        track[0, i, 1] = py
        for m in range(steps):
            px += v * np.cos(th) * dt
            py += v * np.sin(th) * dt
            w = _toward_zero(w, domega_step)
            th += w * dt
            v += min(max(-v / dt, -a_max), a_max) * dt
            track[m + 1, i, 0] = px
            track[m + 1, i, 1] = py
    return track


@njit
def _pair_on_tracks(ta: np.ndarray, i: int, tb: np.ndarray, j: int) -> float:
    best = np.inf
    for m in range(ta.shape[0] - 1):
        best = min(
            best,
            _segment_pair_distance(
                ta[m, i, 0],
                ta[m, i, 1],
                ta[m + 1, i, 0],
                ta[m + 1, i, 1],
                tb[m, j, 0],
                tb[m, j, 1],
                tb[m + 1, j, 0],
                tb[m + 1, j, 1],
            ),
        )
    return best


@njit
def _obstacles_on_track(t: np.ndarray, i: int, racks: np.ndarray, arena: np.ndarray) -> float:
    best = np.inf
    for m in range(t.shape[0] - 1):
        for k in range(racks.shape[0]):
            best = min(
                best, segment_rect_distance(t[m, i, 0], t[m, i, 1], t[m + 1, i, 0], t[m + 1, i, 1], racks[k])
            )
        if arena.shape[0] == 4:
            for e in (m, m + 1):
                ex, ey = t[e, i, 0], t[e, i, 1]
                best = min(best, min(min(ex - arena[0], arena[2] - ex), min(ey - arena[1], arena[3] - ey)))
    return best


@njit
def track_barriers(ta, tb, keep, racks, rack_keep, arena, slack) -> tuple[np.ndarray, np.ndarray]:
    """``h`` rows and their floors from two braking tracks (S, n, 2) of the team (m).

    Rows: pairs first (``(0, 1), (0, 2), ..., (n - 2, n - 1)``), then each
    robot against racks and walls. A pair's row is its smallest clearance
    beyond ``keep`` with both robots on ``ta``, or beyond ``keep - slack`` in
    the three other ways its two robots can be on the tracks (either or both
    on ``tb``); a robot's row likewise on ``ta`` and ``tb`` against
    ``rack_keep`` (``inf`` without racks and walls). The floor of a row is
    ``min(0, its clearance with both robots on tb)``; a row whose floor is
    negative has spent its margin, and gets no slack.
    """
    n = ta.shape[1]
    pairs = n * (n - 1) // 2
    h = np.empty(pairs + n)
    floor = np.empty(pairs + n)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            bb = _pair_on_tracks(tb, i, tb, j) - keep[i, j]
            floor[p] = min(bb, 0.0)
            s = slack if bb >= 0.0 else 0.0
            mixed = min(_pair_on_tracks(tb, i, ta, j), _pair_on_tracks(ta, i, tb, j)) - keep[i, j]
            h[p] = min(_pair_on_tracks(ta, i, ta, j) - keep[i, j], min(mixed, bb) + s)
            p += 1
    for i in range(n):
        ob = _obstacles_on_track(tb, i, racks, arena) - rack_keep[i]
        floor[pairs + i] = min(ob, 0.0)
        s = slack if ob >= 0.0 else 0.0
        h[pairs + i] = min(_obstacles_on_track(ta, i, racks, arena) - rack_keep[i], ob + s)
    return h, floor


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
def next_barriers(
    x, u, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack
) -> tuple[np.ndarray, np.ndarray]:
    """``h`` rows after applying ``u`` (n, 2) in ``x`` (n, 4), any robot possibly braking instead, and floors.

    Robot by robot, the next state is either ``f(x_i, u_i)`` (track ``A``) or,
    should the robot brake this very step (a fault, the team's brake),
    ``f(x_i, B_i)`` (track ``B``, which no input changes); every pair is
    checked on all four combinations, the three with a braking robot against
    the keep-out less ``slack`` (the margin: such a fault may use it up, but
    the bodies do not touch). See :func:`track_barriers`.
    """
    u_brake = braking_inputs(x, u_prev, a_max, domega_step, dt)
    xa = _next_states(x, u, dt)
    xb = _next_states(x, u_brake, dt)
    steps = max(rest_steps(xa, a_max, dt), rest_steps(xb, a_max, dt))
    ta = braking_track(xa, u[:, 1].copy(), a_max, domega_step, dt, steps)
    tb = braking_track(xb, u_brake[:, 1].copy(), a_max, domega_step, dt, steps)
    return track_barriers(ta, tb, keep, racks, rack_keep, arena, slack)


@njit
def safe_margin(x, u, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack) -> float:
    """Smallest row above its floor after ``u`` (m); ``-inf`` when a row is doomed (see ``apply``).

    The whole safe-step test in one compiled call: ``>= 0`` means ``u`` passes unchanged.
    """
    rows, floor = next_barriers(x, u, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack)
    doom = -max(slack, 1e-3)
    best = np.inf
    for r in range(rows.shape[0]):
        if floor[r] < doom:
            return -np.inf
        best = min(best, rows[r] - floor[r])
    return best


@njit
def barrier_jacobian(
    x, u, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack, step_a, step_w
):
    """``h`` after ``u`` and its forward-difference Jacobian in ``u`` (rows of ``h``, ``2 n`` columns).

    Column ``2 i`` is robot ``i``'s acceleration (perturbed by ``step_a``
    m/s^2), column ``2 i + 1`` its yaw rate (``step_w`` rad/s).
    """
    n = x.shape[0]
    h0, _floor = next_barriers(x, u, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack)
    jac = np.zeros((h0.shape[0], 2 * n))
    for i in range(n):
        for c in range(2):
            du = step_a if c == 0 else step_w
            moved = u.copy()
            moved[i, c] += du
            h1, _f = next_barriers(
                x, moved, u_prev, keep, racks, rack_keep, arena, a_max, domega_step, dt, slack
            )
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
    fault_slack : float
        Part of the keep-out a robot that brakes unannounced may use up (m):
        the margin, so that such a fault never brings bodies into contact.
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
    fault_slack: float = 0.0
    sqp_iterations: int = 3
    bisections: int = 12

    @property
    def a_max(self) -> float:
        """Braking deceleration of the backup policy (m/s^2)."""
        return self.limits[2]

    def _geometry(self) -> tuple:
        return (
            self.keep,
            self.racks,
            self.rack_keep,
            self.arena,
            self.a_max,
            self.domega_step,
            self.dt,
            self.fault_slack,
        )

    def rows_and_floors(
        self, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``h`` rows after ``u`` and their floors (:func:`next_barriers`), m."""
        return next_barriers(
            np.ascontiguousarray(x, dtype=float),
            np.ascontiguousarray(u, dtype=float),
            np.ascontiguousarray(u_prev, dtype=float),
            *self._geometry(),
        )

    def barriers_after(self, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """``h`` rows (pairs, then robots against racks and walls) after ``u`` (m)."""
        return self.rows_and_floors(x, u, u_prev)[0]

    def barrier(self, x: np.ndarray, omega: np.ndarray) -> float:
        """``h(x)``: the smallest clearance beyond the keep-out along the braking rollout from ``x`` (m)."""
        x = np.ascontiguousarray(x, dtype=float)
        track = braking_track(
            x,
            np.ascontiguousarray(omega, dtype=float),
            self.a_max,
            self.domega_step,
            self.dt,
            rest_steps(x, self.a_max, self.dt),
        )
        rows, _floor = track_barriers(track, track, self.keep, self.racks, self.rack_keep, self.arena, 0.0)
        return float(np.min(rows))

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
            Smallest ``h`` row above its floor (:func:`track_barriers`) after ``u`` (m).
        infeasible : bool
            True when some pair (or a robot and a rack) would touch even with
            the whole team braking now: those robots brake.
        """
        x = np.ascontiguousarray(x, dtype=float)
        u_nom = np.ascontiguousarray(u_nom, dtype=float)
        u_prev = np.ascontiguousarray(u_prev, dtype=float)
        h = safe_margin(x, u_nom, u_prev, *self._geometry())
        if h >= 0.0:
            return u_nom, float(h), False
        rows, floor = self.rows_and_floors(x, u_nom, u_prev)
        doomed = floor < -max(self.fault_slack, 1e-3)
        if np.any(doomed):
            # contact even with every robot braking now (a robot stopped faster than a_max, or the
            # state began too close): the robots of those rows brake now, the least impact speed
            n = x.shape[0]
            pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
            robots = sorted(
                {
                    r
                    for row in np.flatnonzero(doomed)
                    for r in (pairs[row] if row < len(pairs) else (row - len(pairs),))
                }
            )
            u_brake = braking_inputs(x, u_prev, self.a_max, self.domega_step, self.dt)
            u_nom = u_nom.copy()
            u_nom[robots] = u_brake[robots]
            floor = np.where(doomed, -np.inf, floor)
            h = float(np.min(self.barriers_after(x, u_nom, u_prev) - floor))
            if h >= 0.0:
                return u_nom, h, True
        u = self._sqp(x, u_nom, u_prev, floor)
        if u is not None:
            return u, float(np.min(self.barriers_after(x, u, u_prev) - floor)), bool(np.any(doomed))
        u, h, infeasible = self._braking_blend(x, u_nom, u_prev, floor)
        return u, h, infeasible or bool(np.any(doomed))

    def _sqp(
        self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray, floor: np.ndarray
    ) -> np.ndarray | None:
        """The QP: least weighted change of ``u_nom``, each linearized row >= its floor (re-linearized)."""
        import daqp

        n = x.shape[0]
        lo, hi = self.input_bounds(x, u_prev)
        lo, hi = lo.ravel(), hi.ravel()
        scale = np.tile([1.0 / self.limits[2], 1.0 / self.limits[3]], n)
        hessian = np.diag(scale**2)
        target = u_nom.ravel()
        u = np.clip(target, lo, hi)
        for _ in range(self.sqp_iterations):
            h0, jac = barrier_jacobian(
                x, u.reshape(n, 2), u_prev, *self._geometry(), 1e-4 * self.limits[2], 1e-4 * self.limits[3]
            )
            h0 = h0 - floor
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
            if np.min(self.barriers_after(x, u.reshape(n, 2), u_prev) - floor) >= 0.0:
                return u.reshape(n, 2)
        return None

    def _braking_blend(
        self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray, floor: np.ndarray
    ) -> tuple[np.ndarray, float, bool]:
        """The last resort: the robots of violated rows toward braking, by the largest safe blend factor."""
        n = x.shape[0]
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        u_brake = braking_inputs(x, u_prev, self.a_max, self.domega_step, self.dt)
        members = np.zeros(n, dtype=bool)
        h = self.barriers_after(x, u_nom, u_prev) - floor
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
            h = self.barriers_after(x, u, u_prev) - floor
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
            h_mid = float(np.min(self.barriers_after(x, u, u_prev) - floor))
            if h_mid >= 0.0:
                lo, best_h = mid, h_mid
            else:
                hi = mid
        return np.where(members[:, None], u_brake + lo * (u_nom - u_brake), u_nom), best_h, False
