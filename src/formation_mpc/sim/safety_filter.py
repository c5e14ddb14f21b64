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
above its floor (one compiled call, :func:`screen`; the common case).
Otherwise one more compiled call (:func:`filter_call`, which takes the
screen's floors) finds the call's pairs, brakes doomed robots and solves a
QP for the least change, weighted by the bounds, that keeps every linearized
row above its floor within the input bounds (box, speed after the step,
yaw-rate change), with DAQP, re-linearized up to three times; if that fails,
the robots of the violated rows are blended toward braking (in Python, the
last resort),
``u_B + lambda (u - u_B)``, with the largest ``lambda`` in ``[0, 1]`` found by
bisection (``lambda = 0``, the team braking, always meets the floors).

Cost: only pairs near enough to bind are checked (:func:`filter_pairs`: a
cutoff from each robot's braking reach, found through the cell grid of
:mod:`formation_mpc.core.neighbour_grid`,
:mod:`formation_mpc.sim.neighbours`), so a step costs O(n) in time and memory
for a team spread over the floor; the Jacobian has a row per near pair that is
close to its floor, each touching its two robots, and the QP splits into one
small dense QP per group of robots those rows link, solved by DAQP's C routine
from compiled code (:func:`cluster_step`). The result is the one the all-pairs
filter gives: the pairs left out can change none of its decisions.

Pure numerics: arrays in, arrays out. The kernels compile with numba when it
is installed (:func:`formation_mpc.core.jit.njit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.core.daqp_c import quadprog, settings_buffer, struct_buffers
from formation_mpc.core.jit import njit, njit_borrowing
from formation_mpc.core.sim_kernels import braking_accel, braking_inputs, toward_zero
from formation_mpc.sim.neighbours import SCAN_ALL_BELOW, all_pairs, clusters, near_pairs

ACTIVE_M = 0.02  # m: a row closer than this to its floor enters the QP
CUTOFF_PAD_M = 1e-6  # m: beyond rounding, the room a pair past the cutoff keeps above ACTIVE_M
JACOBIAN_STEP = 1e-4  # forward-difference step, as a share of the input's bound
# the scalars of SafetyFilter.geo[4]
_MARGIN, _VMIN, _VMAX, _AMAX, _WMAX, _DW, _DT, _SLACK = 0, 1, 2, 3, 4, 5, 6, 7


@njit
def _segment_pair_distance_sq(ax, ay, bx, by, cx, cy, dx, dy) -> float:
    """Smallest squared distance (m^2) of two points moving at constant velocity from (a, c) to (b, d)."""
    r0x, r0y = ax - cx, ay - cy
    ex, ey = (bx - dx) - r0x, (by - dy) - r0y
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = min(max(-(r0x * ex + r0y * ey) / ee, 0.0), 1.0)
    px, py = r0x + s * ex, r0y + s * ey
    return px * px + py * py


@njit_borrowing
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


@njit_borrowing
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
        _brake_into(track, i, x[i], omega[i], (a_max, domega_step, dt))
    return track


@njit_borrowing
def _brake_into(track: np.ndarray, i: int, state: np.ndarray, w: float, bounds: tuple) -> None:
    """Robot ``i``'s braking track from ``state`` ``[x, y, theta, v]``, yaw rate ``w``, into ``track[:, i]``.

    ``bounds`` is ``(a_max, domega_step, dt)``.
    """
    a_max, domega_step, dt = bounds
    px, py, th, v = state[0], state[1], state[2], state[3]
    track[0, i, 0] = px
    track[0, i, 1] = py
    c, s = np.cos(th), np.sin(th)
    for m in range(track.shape[0] - 1):
        px += v * c * dt
        py += v * s * dt
        w = toward_zero(w, domega_step)
        if w != 0.0:  # the heading turns: its cosine and sine anew (else they stand)
            th += w * dt
            c, s = np.cos(th), np.sin(th)
        v += braking_accel(v, a_max, dt) * dt
        track[m + 1, i, 0] = px
        track[m + 1, i, 1] = py


@njit_borrowing
def _pair_on_tracks(ta: np.ndarray, i: int, tb: np.ndarray, j: int) -> float:
    """Smallest distance (m) of robot ``i`` on ``ta`` and robot ``j`` on ``tb``, step segment by segment."""
    best = np.inf
    for m in range(ta.shape[0] - 1):
        best = min(
            best,
            _segment_pair_distance_sq(
                ta[m, i, 0], ta[m, i, 1], ta[m + 1, i, 0], ta[m + 1, i, 1],
                tb[m, j, 0], tb[m, j, 1], tb[m + 1, j, 0], tb[m + 1, j, 1],
            ),
        )
    return np.sqrt(best)


@njit_borrowing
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


@njit_borrowing
def _pair_row(ai, ia, aj, ja, tb, i, j, keep, slack) -> tuple[float, float]:
    """One pair's row and floor: robot ``i`` on track ``ai[:, ia]`` or ``tb[:, i]``, ``j`` likewise (m)."""
    bb = _pair_on_tracks(tb, i, tb, j)
    row = _row_of(bb, _pair_on_tracks(tb, i, aj, ja), _pair_on_tracks(ai, ia, tb, j),
                  _pair_on_tracks(ai, ia, aj, ja), keep, slack)
    return row, min(bb - keep, 0.0)


@njit
def _row_of(bb: float, ba: float, ab: float, aa: float, keep: float, slack: float) -> float:
    """A pair's row from its four distances (m): both braking, ``i`` braking, ``j`` braking, neither."""
    bb = bb - keep
    s = slack if bb >= 0.0 else 0.0
    mixed = min(ba, ab) - keep
    return min(aa - keep, min(mixed, bb) + s)


@njit_borrowing
def _robot_row(ai, ia, tb, i, racks, keep, arena, slack) -> tuple[float, float]:
    """One robot's row and floor against racks and walls (m); ``inf`` and 0 without them."""
    ob = _obstacles_on_track(tb, i, racks, arena) - keep
    s = slack if ob >= 0.0 else 0.0
    return min(_obstacles_on_track(ai, ia, racks, arena) - keep, ob + s), min(ob, 0.0)


@njit
def _track_boxes(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """Each robot's bounding box (n, 4) ``x0, y0, x1, y1`` over the points of both its tracks (m)."""
    n = ta.shape[1]
    box = np.empty((n, 4))
    for i in range(n):
        box[i, 0], box[i, 1] = ta[0, i, 0], ta[0, i, 1]
        box[i, 2], box[i, 3] = box[i, 0], box[i, 1]
        for t in (ta, tb):
            for m in range(t.shape[0]):
                box[i, 0] = min(box[i, 0], t[m, i, 0])
                box[i, 1] = min(box[i, 1], t[m, i, 1])
                box[i, 2] = max(box[i, 2], t[m, i, 0])
                box[i, 3] = max(box[i, 3], t[m, i, 1])
    return box


@njit_borrowing
def _box_gap(box: np.ndarray, i: int, j: int) -> float:
    """Distance (m) between two robots' boxes: no point of either's tracks is closer to the other's."""
    dx = max(max(box[j, 0] - box[i, 2], box[i, 0] - box[j, 2]), 0.0)
    dy = max(max(box[j, 1] - box[i, 3], box[i, 1] - box[j, 3]), 0.0)
    return np.hypot(dx, dy)


@njit
def track_rows(ta, tb, pairs, geo, slack, skip_above) -> tuple[np.ndarray, np.ndarray]:
    """``h`` rows and their floors from two braking tracks (S, n, 2) of the team (m).

    Rows: the listed ``pairs`` (P, 2) first, then each robot against racks
    and walls. A pair's row is its smallest clearance beyond its keep-out
    ``r_i + r_j + margin`` with both robots on ``ta``, or beyond the keep-out
    less ``slack`` in the three other ways its two robots can be on the
    tracks (either or both on ``tb``); a robot's row likewise on ``ta`` and
    ``tb`` against its rack keep-out (``inf`` without racks and walls). The
    floor of a row is ``min(0, its clearance with both robots on tb)``; a row
    whose floor is negative has spent its margin, and gets no slack.
    ``geo`` is :attr:`SafetyFilter.geo`.

    A pair whose tracks' bounding boxes are ``skip_above + CUTOFF_PAD_M`` (m)
    or more beyond its keep-out is not traced: its row is that lower bound
    (to rounding) and its floor 0 (exact: its braking row is above 0 too).
    ``inf`` traces every pair.
    """
    radii, racks, rack_keep, arena, par = geo
    n_pairs, n = pairs.shape[0], ta.shape[1]
    h = np.empty(n_pairs + n)
    floor = np.empty(n_pairs + n)
    box = _track_boxes(ta, tb) if skip_above < np.inf else np.empty((0, 4))
    for p in range(n_pairs):
        i, j = pairs[p, 0], pairs[p, 1]
        keep = radii[i] + radii[j] + par[_MARGIN]
        bound = _box_gap(box, i, j) - keep if skip_above < np.inf else -np.inf
        if bound >= skip_above + CUTOFF_PAD_M:  # the pad: past the bound's rounding
            h[p], floor[p] = bound, 0.0
        else:
            h[p], floor[p] = _pair_row(ta, i, ta, j, tb, i, j, keep, slack)
    for i in range(n):
        h[n_pairs + i], floor[n_pairs + i] = _robot_row(ta, i, tb, i, racks, rack_keep[i], arena, slack)
    return h, floor


@njit
def team_tracks(x, u, u_prev, par, extra_speed) -> tuple[np.ndarray, np.ndarray]:
    """Braking tracks (S + 1, n, 2) after ``u`` (track ``A``) and after braking now (track ``B``).

    ``S`` covers every robot coming to rest, with ``extra_speed`` (m/s) of
    room on the fastest (a perturbed input); a robot at rest stays, so a
    longer track changes no row.
    """
    a_max, dw, dt = par[_AMAX], par[_DW], par[_DT]
    n = x.shape[0]
    worst = 0.0
    for i in range(n):  # the next speeds under u and under braking
        v = x[i, 3]
        worst = max(worst, abs(v + u[i, 0] * dt) + extra_speed, abs(v + braking_accel(v, a_max, dt) * dt))
    steps = int(np.ceil(worst / (a_max * dt) - 1e-9)) + 1
    ta = np.empty((steps + 1, n, 2))
    tb = np.empty((steps + 1, n, 2))
    bounds = (a_max, dw, dt)
    for i in range(n):  # braking_track from the next states under u and under braking_inputs
        th, v = x[i, 2], x[i, 3]
        px = x[i, 0] + v * np.cos(th) * dt
        py = x[i, 1] + v * np.sin(th) * dt
        _brake_into(ta, i, (px, py, th + u[i, 1] * dt, v + u[i, 0] * dt), u[i, 1], bounds)
        w = toward_zero(u_prev[i, 1], dw)
        _brake_into(tb, i, (px, py, th + w * dt, v + braking_accel(v, a_max, dt) * dt), w, bounds)
    return ta, tb


@njit
def next_rows(x, u, u_prev, geo, pairs, skip_above) -> tuple[np.ndarray, np.ndarray]:
    """``h`` rows after applying ``u`` (n, 2) in ``x`` (n, 4), any robot possibly braking instead, and floors.

    Robot by robot, the next state is either ``f(x_i, u_i)`` (track ``A``) or,
    should the robot brake this very step (a fault, the team's brake),
    ``f(x_i, B_i)`` (track ``B``, which no input changes); every listed pair is
    checked on all four combinations, the three with a braking robot against
    the keep-out less the fault slack (the margin: such a fault may use it
    up, but the bodies do not touch). See :func:`track_rows` and its
    ``skip_above``.
    """
    par = geo[4]
    ta, tb = team_tracks(x, u, u_prev, par, 0.0)
    return track_rows(ta, tb, pairs, geo, par[_SLACK], skip_above)


@njit
def braking_reach(speed: float, a_max: float, dt: float) -> float:
    """Path length (m) of a braking rollout that starts at ``speed`` (m/s): ``dt sum_m |v_m|``.

    The speeds of :func:`braking_track`, ``|v_{m+1}| = max(|v_m| - a_max dt, 0)``;
    at most ``|v| dt + v^2 / (2 a_max)``.
    """
    s, total = abs(speed), 0.0
    while s > 0.0:
        total += s * dt
        s = s - a_max * dt if s > a_max * dt else 0.0
    return total


@njit
def filter_pairs(x, u, u_prev, geo) -> np.ndarray:
    """The pairs (P, 2) whose rows can matter in this step's filter call: all others cannot bind.

    Cutoff: the pair ``(i, j)`` is listed when ``||q_i - q_j|| < L_i + L_j +
    r_i + r_j + margin + ACTIVE_M + CUTOFF_PAD_M``, with ``q_i = p_i + v_i
    (cos theta_i, sin theta_i) dt`` the robot's next position and ``L_i`` the
    :func:`braking_reach` of the fastest next speed ``|v_i + a dt|`` over the
    accelerations the call may try: the asked one, braking's, and the box of
    :meth:`SafetyFilter.input_bounds` widened by the Jacobian's step.

    Why it is safe: ``q_i`` does not depend on the input (Euler moves the
    position with the current speed and heading), every point of either track
    of robot ``i`` lies within the track's path length of ``q_i``, and that
    length grows with the next speed, so under every input the call evaluates
    (the asked one, the box, braking, blends of the asked and braking
    inputs, the QP's iterates, clipped to the box) robot ``i`` stays in the disc
    of radius ``L_i`` around ``q_i``. Every segment of a track lies in the
    disc (it is convex), so on any combination of tracks the pair is at least
    ``||q_i - q_j|| - L_i - L_j`` apart: a pair not listed has its row and
    its braking row at least ``ACTIVE_M + CUTOFF_PAD_M`` above its keep-out,
    so its floor is 0 and its row is never below its floor, never doomed,
    never in the QP (rows enter it below ``ACTIVE_M``) and never the worst row
    of the braking blend. Leaving it out changes no input the filter returns.
    """
    radii, _racks, _rack_keep, _arena, par = geo
    dt, a_max = par[_DT], par[_AMAX]
    u_brake = braking_inputs(x, u_prev, a_max, par[_DW], dt)
    step_a = JACOBIAN_STEP * a_max
    n = x.shape[0]
    q = np.empty((n, 2))
    reach = np.empty(n)
    rest = 0.5 * (par[_MARGIN] + ACTIVE_M + CUTOFF_PAD_M)
    for i in range(n):
        v, th = x[i, 3], x[i, 2]
        q[i, 0] = x[i, 0] + v * np.cos(th) * dt
        q[i, 1] = x[i, 1] + v * np.sin(th) * dt
        lo = max(-a_max, (par[_VMIN] - v) / dt)
        hi = max(min(a_max, (par[_VMAX] - v) / dt), lo)
        a_lo = min(min(u[i, 0], u_brake[i, 0]), lo) - step_a
        a_hi = max(max(u[i, 0], u_brake[i, 0]), hi) + step_a
        fastest = max(abs(v + a_lo * dt), abs(v + a_hi * dt))
        reach[i] = braking_reach(fastest, a_max, dt) * (1.0 + 1e-12) + radii[i] + rest
    return near_pairs(q, reach)


@njit_borrowing
def _margin(h: np.ndarray, floor: np.ndarray, slack: float) -> float:
    doom = -max(slack, 1e-3)
    best = np.inf
    for r in range(h.shape[0]):
        if floor[r] < doom:
            return -np.inf
        best = min(best, h[r] - floor[r])
    return best


@njit
def step_pairs(x, u, u_prev, geo, fixed) -> np.ndarray:
    """The pairs a filter call checks: ``fixed`` (P, 2) when it lists any, else :func:`filter_pairs`.

    A small team passes all its pairs once (:attr:`SafetyFilter.fixed_pairs`):
    the far ones among them cannot bind either, and no search is needed.
    """
    return fixed if fixed.shape[0] > 0 else filter_pairs(x, u, u_prev, geo)


@njit
def track_pairs(ta, tb, geo) -> np.ndarray:
    """The pairs (P, 2) whose rows on these tracks can be below ``ACTIVE_M``: all others are not.

    Each robot's tracks lie in their bounding box, and the box in the disc
    around its centre through its corners; a pair is listed when those discs
    are closer than its keep-out plus ``ACTIVE_M`` (and ``CUTOFF_PAD_M``), so
    a pair left out has every track point that far apart: its row is at least
    ``ACTIVE_M`` and its floor 0. Valid for these tracks only (one input);
    :func:`filter_pairs` holds for every input a filter call tries.
    """
    radii, _racks, _rack_keep, _arena, par = geo
    box = _track_boxes(ta, tb)
    centre = np.empty((box.shape[0], 2))
    reach = np.empty(box.shape[0])
    rest = 0.5 * (par[_MARGIN] + ACTIVE_M + CUTOFF_PAD_M)
    for i in range(box.shape[0]):
        centre[i, 0] = 0.5 * (box[i, 0] + box[i, 2])
        centre[i, 1] = 0.5 * (box[i, 1] + box[i, 3])
        half = 0.5 * np.hypot(box[i, 2] - box[i, 0], box[i, 3] - box[i, 1])
        reach[i] = half * (1.0 + 1e-12) + radii[i] + rest
    return near_pairs(centre, reach)


@njit
def safe_margin(x, u, u_prev, geo, fixed) -> float:
    """Smallest row above its floor after ``u`` (m); ``-inf`` when a row is doomed (see ``apply``).

    The whole safe-step test in one compiled call: both tracks, the pairs
    (``fixed`` when it lists any, else :func:`track_pairs` on these tracks),
    the rows. ``>= 0`` means ``u`` passes unchanged. Exact when it is below
    ``ACTIVE_M``; otherwise at least ``ACTIVE_M`` (pairs whose tracks are that
    far apart beyond their keep-out are not traced).
    """
    return screen(x, u, u_prev, geo, fixed, np.empty(0))


@njit
def screen(x, u, u_prev, geo, fixed, floor_out) -> float:
    """:func:`safe_margin`, keeping the rows' floors in ``floor_out`` when it is their size (``fixed`` pairs).

    A failed test then hands :func:`filter_call` the floors it would compute again.
    """
    par = geo[4]
    ta, tb = team_tracks(x, u, u_prev, par, 0.0)
    pairs = fixed if fixed.shape[0] > 0 else track_pairs(ta, tb, geo)
    h, floor = track_rows(ta, tb, pairs, geo, par[_SLACK], ACTIVE_M)
    if fixed.shape[0] > 0 and floor_out.shape[0] == floor.shape[0]:
        floor_out[:] = floor
    return _margin(h, floor, par[_SLACK])


@njit
def _perturbed_tracks(x, u, involved, par, steps) -> np.ndarray:
    """Track ``A`` (2, S + 1, n, 2) of each involved robot, acceleration (0) or yaw rate (1) stepped."""
    dt = par[_DT]
    bounds = (par[_AMAX], par[_DW], dt)
    step = (JACOBIAN_STEP * par[_AMAX], JACOBIAN_STEP * par[_WMAX])
    out = np.zeros((2, steps + 1, x.shape[0], 2))
    state = np.empty(4)
    for i in range(x.shape[0]):
        if not involved[i]:
            continue
        for c in range(2):
            a = u[i, 0] + (step[0] if c == 0 else 0.0)
            w = u[i, 1] + (step[1] if c == 1 else 0.0)
            state[0] = x[i, 0] + x[i, 3] * np.cos(x[i, 2]) * dt  # as team_tracks
            state[1] = x[i, 1] + x[i, 3] * np.sin(x[i, 2]) * dt
            state[2] = x[i, 2] + w * dt
            state[3] = x[i, 3] + a * dt
            _brake_into(out[c], i, state, w, bounds)
    return out


@njit
def _row_members(pairs: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The robots (R, 2) of each row: a pair's two, or one robot and -1 (rows past the pairs)."""
    out = np.full((rows.shape[0], 2), -1, dtype=np.int64)
    for k in range(rows.shape[0]):
        r = rows[k]
        if r < pairs.shape[0]:
            out[k, 0], out[k, 1] = pairs[r, 0], pairs[r, 1]
        else:
            out[k, 0] = r - pairs.shape[0]
    return out


@njit
def active_jacobian(x, u, u_prev, geo, pairs, floor) -> tuple:
    """Rows above their floors after ``u``, the rows below ``ACTIVE_M`` and their forward-difference Jacobian.

    Returns ``(rel, active, members, jac)``: ``rel`` (rows,) each row less
    its floor (m); ``active`` (R,) the rows with ``rel < ACTIVE_M`` (none
    when every row is at or above its floor: nothing to solve);
    ``members`` (R, 2) their robots (:func:`_row_members`); ``jac`` (R, 4)
    the derivatives (m per m/s^2, m per rad/s) of each active row in
    ``a_i, omega_i, a_j, omega_j`` of its robots ``i, j``. Only a row's own
    robots move it, so each column is one robot's track recomputed with its
    acceleration (yaw rate) stepped by ``JACOBIAN_STEP`` times its bound.
    """
    radii, racks, rack_keep, arena, par = geo
    slack = par[_SLACK]
    du = (JACOBIAN_STEP * par[_AMAX], JACOBIAN_STEP * par[_WMAX])
    ta, tb = team_tracks(x, u, u_prev, par, du[0] * par[_DT])
    h, _floor = track_rows(ta, tb, pairs, geo, slack, ACTIVE_M)
    rel = h - floor
    if np.min(rel) >= 0.0:  # every row at or above its floor: the QP is done, no Jacobian needed
        return rel, np.zeros(0, dtype=np.int64), np.zeros((0, 2), dtype=np.int64), np.zeros((0, 4))
    active = np.flatnonzero(rel < ACTIVE_M)
    members = _row_members(pairs, active)
    involved = np.zeros(x.shape[0], dtype=np.bool_)
    for k in range(members.shape[0]):
        for c in range(2):
            if members[k, c] >= 0:
                involved[members[k, c]] = True
    moved = _perturbed_tracks(x, u, involved, par, ta.shape[0] - 1)
    jac = np.zeros((active.shape[0], 4))
    for k in range(active.shape[0]):
        i, j, r = members[k, 0], members[k, 1], active[k]
        keep = bb = ba = ab = 0.0
        if j >= 0:  # the distances no perturbation of one robot changes, once (as _pair_row has them)
            keep = radii[i] + radii[j] + par[_MARGIN]
            bb = _pair_on_tracks(tb, i, tb, j)
            ba, ab = _pair_on_tracks(tb, i, ta, j), _pair_on_tracks(ta, i, tb, j)
        for c in range(2):
            tm = moved[c]
            if j < 0:
                h1 = _robot_row(tm, i, tb, i, racks, rack_keep[i], arena, slack)[0]
                hj = h[r]
            else:  # _pair_row with robot i, then robot j, on its perturbed track tm
                mi, mj = _pair_on_tracks(tm, i, tb, j), _pair_on_tracks(tb, i, tm, j)
                h1 = _row_of(bb, ba, mi, _pair_on_tracks(tm, i, ta, j), keep, slack)
                hj = _row_of(bb, mj, ab, _pair_on_tracks(ta, i, tm, j), keep, slack)
            for col, value in ((c, h1), (2 + c, hj)):
                d = value - h[r]
                if np.isfinite(d):
                    jac[k, col] = d / du[c]
    return rel, active, members, jac


@njit
def _cluster_qp(vars_, rows, members, jac, rel, box, buffers) -> int:
    """One cluster's QP through DAQP's C routine; the change lands in ``buffers[0]`` at ``vars_``.

    ``vars_`` (2 k,) the cluster's input indices (``2 i`` and ``2 i + 1`` of
    each robot ``i``), ``rows`` its active rows (indices into ``members``,
    ``jac``, ``rel``), ``box`` ``(u, target, lo, hi, weight)`` over all
    inputs. Returns DAQP's exit flag.
    """
    d_all, raw = buffers
    u, target, lo, hi, weight = box
    nv, nr = vars_.shape[0], rows.shape[0]
    local = np.full(u.shape[0], -1, dtype=np.int64)
    for k in range(nv):
        local[vars_[k]] = k
    hess = np.zeros((nv, nv))
    f = np.empty(nv)
    a = np.zeros((nr, nv))
    upper = np.empty(nv + nr)
    lower = np.empty(nv + nr)
    for k in range(nv):
        g = vars_[k]
        hess[k, k] = weight[g] * weight[g]
        f[k] = hess[k, k] * (u[g] - target[g])
        upper[k], lower[k] = hi[g] - u[g], lo[g] - u[g]
    for q in range(nr):
        r = rows[q]
        for c in range(4):
            robot = members[r, c // 2]
            if robot >= 0:
                a[q, local[2 * robot + c % 2]] = -jac[r, c]
        upper[nv + q], lower[nv + q] = rel[r] - 1e-4, -1e30
    d = np.zeros(nv)
    sense = np.zeros(nv + nr, dtype=np.int32)
    flag, _iterations = quadprog(
        (hess.ravel(), f, a.ravel(), upper, lower, sense, d, np.zeros(nv + nr)), (nv, nv + nr, nv), raw
    )
    for k in range(nv):
        d_all[vars_[k]] = d[k]
    return flag


@njit
def cluster_step(members, jac, rel_active, box, raw) -> tuple[np.ndarray, bool]:
    """The QP's step ``d`` (2 n,) from ``u``: one small dense QP per group of robots the active rows link.

    The QP (least ``|W (u + d - target)|^2`` with ``lo <= u + d <= hi`` and each
    active row's linearization ``rel + J d >= 1e-4``) has a diagonal Hessian
    and rows that touch only their own robots, so it splits exactly into one
    QP per connected group (:func:`formation_mpc.sim.neighbours.clusters`);
    a robot in no active row takes its box-clipped target. ``box`` is
    ``(u, target, lo, hi, weight)`` (2 n,) each; ``raw`` DAQP's buffers.
    Returns the step and whether every group's QP was solved.
    """
    u, target, lo, hi, _weight = box
    n = u.shape[0] // 2
    label = clusters(members, n)
    d = np.empty(2 * n)
    for g in range(2 * n):
        d[g] = min(max(target[g], lo[g]), hi[g]) - u[g]
    groups = int(np.max(label)) + 1 if n > 0 else 0
    row_group = np.empty(members.shape[0], dtype=np.int64)
    for k in range(members.shape[0]):
        row_group[k] = label[members[k, 0]]
    for c in range(groups):
        robots = np.flatnonzero(label == c)
        vars_ = np.empty(2 * robots.shape[0], dtype=np.int64)
        vars_[0::2] = 2 * robots
        vars_[1::2] = 2 * robots + 1
        flag = _cluster_qp(vars_, np.flatnonzero(row_group == c), members, jac, rel_active, box, (d, raw))
        if flag < 1:
            return d, False
    return d, True


@njit
def input_box(x, u_prev, par) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (2 n,) on ``[a_0, omega_0, a_1, ...]``: box, speed after one step, yaw-rate change."""
    n = x.shape[0]
    lo, hi = np.empty(2 * n), np.empty(2 * n)
    v_min, v_max, a_max, w_max, dw, dt = par[_VMIN], par[_VMAX], par[_AMAX], par[_WMAX], par[_DW], par[_DT]
    for i in range(n):
        v = x[i, 3]
        lo[2 * i] = max(-a_max, (v_min - v) / dt)
        hi[2 * i] = max(min(a_max, (v_max - v) / dt), lo[2 * i])
        lo[2 * i + 1] = max(-w_max, u_prev[i, 1] - dw)
        hi[2 * i + 1] = max(min(w_max, u_prev[i, 1] + dw), lo[2 * i + 1])
    return lo, hi


@njit
def sqp(x, u_nom, u_prev, geo, pairs, floor, raw, iterations) -> tuple[np.ndarray, float, bool]:
    """The QP: least weighted change of ``u_nom`` keeping each linearized row >= its floor, re-linearized.

    Weights ``1 / a_max`` and ``1 / omega_max``; bounds :func:`input_box`;
    rows below ``ACTIVE_M`` linearized by :func:`active_jacobian` and solved
    by :func:`cluster_step` up to ``iterations`` times, each step clipped to
    the box. Returns the inputs (n, 2), their smallest row above its floor
    (m) and whether every row ends at or above its floor (else the caller
    falls back to the braking blend).
    """
    n = x.shape[0]
    par = geo[4]
    lo, hi = input_box(x, u_prev, par)
    weight = np.empty(2 * n)
    weight[0::2] = 1.0 / par[_AMAX]
    weight[1::2] = 1.0 / par[_WMAX]
    target = u_nom.ravel().copy()
    u = np.minimum(np.maximum(target, lo), hi)
    rel, active, members, jac = active_jacobian(x, u.reshape(n, 2), u_prev, geo, pairs, floor)
    for k in range(iterations):
        if np.min(rel) >= 0.0:
            return u.reshape(n, 2), np.min(rel), True
        d, solved = cluster_step(members, jac, rel[active], (u, target, lo, hi, weight), raw)
        if not solved:
            return u.reshape(n, 2), -np.inf, False
        u = np.minimum(np.maximum(u + d, lo), hi)
        if k + 1 < iterations:  # the rows after the step, and the next linearization
            rel, active, members, jac = active_jacobian(x, u.reshape(n, 2), u_prev, geo, pairs, floor)
        else:
            rel = next_rows(x, u.reshape(n, 2), u_prev, geo, pairs, ACTIVE_M)[0] - floor
    return u.reshape(n, 2), np.min(rel), np.min(rel) >= 0.0


@njit
def _rows_to_check(x, u, u_prev, geo, fixed) -> tuple:
    """The safe-step test and, when it fails, the rows of the whole call: ``(margin, pairs, floor)``.

    ``margin`` is :func:`safe_margin`; below 0, ``pairs`` are the call's pairs
    (:func:`step_pairs`) and ``floor`` their rows' floors after ``u``
    (:func:`next_rows`), from the same two tracks.
    """
    par = geo[4]
    slack = par[_SLACK]
    ta, tb = team_tracks(x, u, u_prev, par, 0.0)
    pairs = fixed if fixed.shape[0] > 0 else track_pairs(ta, tb, geo)
    h, floor = track_rows(ta, tb, pairs, geo, slack, ACTIVE_M)
    margin = _margin(h, floor, slack)
    if margin < 0.0 and fixed.shape[0] == 0:  # the test's pairs hold for u alone: the call's instead
        pairs = filter_pairs(x, u, u_prev, geo)
        h, floor = track_rows(ta, tb, pairs, geo, slack, ACTIVE_M)
    return margin, pairs, floor


@njit
def filter_call(x, u_nom, u_prev, geo, fixed, raw, iterations, screened) -> tuple:
    """:meth:`SafetyFilter.apply` up to the braking blend, in one compiled call.

    ``screened``: the floors :func:`screen` kept of ``u_nom`` on the ``fixed``
    pairs, which failed the test; empty to test here.

    Returns ``(u, h, doomed, done, pairs, floor)``: the inputs and their
    smallest row above its floor (m), whether a row was doomed (its robots
    brake), and ``done``; when not done, the QP failed and the caller blends
    ``u`` (the asked inputs, doomed robots braking) toward braking on
    ``pairs`` with ``floor``.
    """
    if fixed.shape[0] > 0 and screened.shape[0] > 0:
        pairs, floor = fixed, screened.copy()
    else:
        margin, pairs, floor = _rows_to_check(x, u_nom, u_prev, geo, fixed)
        if margin >= 0.0:
            return u_nom, margin, False, True, pairs, floor
    par = geo[4]
    doom = -max(par[_SLACK], 1e-3)
    doomed = np.flatnonzero(floor < doom)
    if doomed.shape[0] > 0:
        # contact even with every robot braking now (a robot stopped faster than a_max, or the
        # state began too close): the robots of those rows brake now, the least impact speed
        members = _row_members(pairs, doomed)
        u_brake = braking_inputs(x, u_prev, par[_AMAX], par[_DW], par[_DT])
        u_nom = u_nom.copy()
        for k in range(members.shape[0]):
            for c in range(2):
                i = members[k, c]
                if i >= 0:
                    u_nom[i, 0], u_nom[i, 1] = u_brake[i, 0], u_brake[i, 1]
        for r in doomed:
            floor[r] = -np.inf
        h = np.min(next_rows(x, u_nom, u_prev, geo, pairs, ACTIVE_M)[0] - floor)
        if h >= 0.0:
            return u_nom, h, True, True, pairs, floor
    u, h, solved = sqp(x, u_nom, u_prev, geo, pairs, floor, raw, iterations)
    if solved:
        return u, h, doomed.shape[0] > 0, True, pairs, floor
    return u_nom, h, doomed.shape[0] > 0, False, pairs, floor


@njit
def _min_first(h: np.ndarray) -> tuple[float, int]:
    """``(np.min(h), np.argmin(h))`` as numpy has them: NaN and its first index when there is one."""
    best, at = h[0], 0
    for r in range(h.shape[0]):
        if np.isnan(h[r]):
            return h[r], r
        if h[r] < best:
            best, at = h[r], r
    return best, at


@njit
def _lowest_rows(x, u, u_prev, geo, pairs, floor) -> tuple[float, int]:
    """The smallest row above its floor after ``u`` (m) and its index (:func:`_min_first`)."""
    return _min_first(next_rows(x, u, u_prev, geo, pairs, ACTIVE_M)[0] - floor)


@njit
def _blended(u_brake, u_nom, members, factor) -> np.ndarray:
    """``u_B + factor (u - u_B)`` for the ``members`` robots, ``u`` for the others (n, 2).

    ``factor`` None: ``u_B`` itself for the members.
    """
    out = u_nom.copy()
    for i in range(u_nom.shape[0]):
        if members[i]:
            for c in range(2):
                if factor is None:
                    out[i, c] = u_brake[i, c]
                else:
                    out[i, c] = u_brake[i, c] + factor * (u_nom[i, c] - u_brake[i, c])
    return out


@njit
def resolve_inputs(x, u_nom, u_prev, filt: tuple, limits: tuple, screened) -> tuple:
    """:meth:`SafetyFilter.resolve` in one compiled call: :func:`filter_call`, then the braking blend if due.

    ``filt`` is ``(geo, fixed_pairs, raw)`` of the filter, ``limits``
    ``(sqp_iterations, bisections)``, ``screened`` as for :func:`filter_call`.
    Returns ``(u, h, infeasible)`` as :meth:`SafetyFilter.apply` does.
    """
    geo, fixed, raw = filt
    u, h, doomed, done, pairs, floor = filter_call(x, u_nom, u_prev, geo, fixed, raw, limits[0], screened)
    if done:
        return u, h, doomed
    u, h, infeasible = braking_blend(x, u, u_prev, geo, pairs, floor, limits[1])
    return u, h, infeasible or doomed


@njit
def braking_blend(x, u_nom, u_prev, geo, pairs, floor, bisections) -> tuple[np.ndarray, float, bool]:
    """The last resort: the robots of violated rows toward braking, by the largest safe blend factor.

    Robots join the braking set row by row (the worst row's robots first)
    until the rows meet their floors (or every robot brakes); then the
    factor ``lambda`` of ``u_B + lambda (u - u_B)`` for the set is bisected
    ``bisections`` times. Returns the inputs (n, 2), their smallest row above
    its floor (m) and True when even the best set braking left a row below
    its floor.
    """
    n = x.shape[0]
    par = geo[4]
    u_brake = braking_inputs(x, u_prev, par[_AMAX], par[_DW], par[_DT])
    members = np.zeros(n, dtype=np.bool_)
    low, worst = _lowest_rows(x, u_nom, u_prev, geo, pairs, floor)
    best_u, best_h = u_nom, low
    while True:
        grow = _row_members(pairs, np.array([worst]))[0]
        if (grow[0] < 0 or members[grow[0]]) and (grow[1] < 0 or members[grow[1]]):
            if np.all(members):
                break
            members[:] = True
        for i in grow:
            if i >= 0:
                members[i] = True
        u = _blended(u_brake, u_nom, members, None)
        low, worst = _lowest_rows(x, u, u_prev, geo, pairs, floor)
        if low > best_h:
            best_u, best_h = u, low
        if best_h >= 0.0:
            break
    if best_h < 0.0:
        return best_u, best_h, True
    lo, hi = 0.0, 1.0
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        h_mid = _lowest_rows(x, _blended(u_brake, u_nom, members, mid), u_prev, geo, pairs, floor)[0]
        if h_mid >= 0.0:
            lo, best_h = mid, h_mid
        else:
            hi = mid
    return _blended(u_brake, u_nom, members, lo), best_h, False


@dataclass(frozen=True)
class SafetyFilter:
    """The team's safety filter with its geometry and bounds.

    Attributes
    ----------
    radii : ndarray, shape (n,)
        Body radius of each robot (m).
    pair_margin : float
        What every pair keeps beyond touching (m): the pair ``(i, j)`` keeps
        its centres ``r_i + r_j + pair_margin`` apart.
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

    radii: np.ndarray
    pair_margin: float
    racks: np.ndarray
    rack_keep: np.ndarray
    arena: np.ndarray
    limits: tuple[float, float, float, float]
    domega_step: float
    dt: float
    fault_slack: float = 0.0
    sqp_iterations: int = 3
    bisections: int = 12

    def __post_init__(self) -> None:
        v_min, v_max, a_max, w_max = self.limits
        par = np.array(
            [self.pair_margin, v_min, v_max, a_max, w_max, self.domega_step, self.dt, self.fault_slack]
        )
        arrays = (self.radii, self.racks, self.rack_keep, self.arena)
        object.__setattr__(
            self, "geo", tuple(np.ascontiguousarray(a, dtype=float) for a in arrays) + (par,)
        )
        object.__setattr__(self, "_raw", struct_buffers() + (settings_buffer(1e-6, 10000),))
        n = self.radii.shape[0]
        fixed = all_pairs(n) if n < SCAN_ALL_BELOW else np.zeros((0, 2), dtype=np.int64)
        object.__setattr__(self, "fixed_pairs", fixed)
        # the floors of the fixed pairs' and the robots' rows, kept by the screen for the rest of a call
        object.__setattr__(self, "_floor", np.empty(fixed.shape[0] + n if fixed.shape[0] else 0))

    @property
    def a_max(self) -> float:
        """Braking deceleration of the backup policy (m/s^2)."""
        return self.limits[2]

    @property
    def keep(self) -> np.ndarray:
        """Centre distance every pair keeps (n, n), m: ``r_i + r_j + pair_margin`` (0 on the diagonal)."""
        keep = self.radii[:, None] + self.radii[None, :] + self.pair_margin
        np.fill_diagonal(keep, 0.0)
        return keep

    def pairs(self, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The pairs (P, 2) a filter call on ``x, u, u_prev`` checks (:func:`step_pairs`)."""
        return step_pairs(*_arrays(x, u, u_prev), self.geo, self.fixed_pairs)

    def rows_and_floors(
        self, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray, pairs: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``h`` rows after ``u`` and their floors (:func:`next_rows`), m; every pair unless ``pairs``."""
        x, u, u_prev = _arrays(x, u, u_prev)
        return next_rows(x, u, u_prev, self.geo, all_pairs(x.shape[0]) if pairs is None else pairs, np.inf)

    def barriers_after(
        self, x: np.ndarray, u: np.ndarray, u_prev: np.ndarray, pairs: np.ndarray | None = None
    ) -> np.ndarray:
        """``h`` rows (pairs, then robots against racks and walls) after ``u`` (m)."""
        return self.rows_and_floors(x, u, u_prev, pairs)[0]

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
        rows, _floor = track_rows(track, track, all_pairs(x.shape[0]), self.geo, 0.0, np.inf)
        return float(np.min(rows))

    def input_bounds(self, x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (n, 2) on ``[a, omega]``: box, speed after one step, yaw-rate change."""
        lo, hi = input_box(*_arrays(x, u_prev), self.geo[4])
        return lo.reshape(-1, 2), hi.reshape(-1, 2)

    def apply(self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Safe inputs for states ``x`` (n, 4), given the asked ``u_nom`` and last applied ``u_prev`` (n, 2).

        Returns
        -------
        u : ndarray, shape (n, 2)
            Inputs to apply; ``u_nom`` itself when it is safe.
        h : float
            Smallest ``h`` row above its floor (:func:`track_rows`) after ``u``
            (m), over the pairs near enough to matter (:func:`safe_margin`).
        infeasible : bool
            True when some pair (or a robot and a rack) would touch even with
            the whole team braking now: those robots brake.
        """
        x, u_nom, u_prev = _arrays(x, u_nom, u_prev)
        floor = self._floor
        h = screen(x, u_nom, u_prev, self.geo, self.fixed_pairs, floor)  # (one small call: the common case)
        if h >= 0.0:
            return u_nom, float(h), False
        return self.resolve(x, u_nom, u_prev, floor)

    def resolve(
        self, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray, screened: np.ndarray | None = None
    ) -> tuple[np.ndarray, float, bool]:
        """:meth:`apply` once ``u_nom`` failed the safe-step test (:func:`safe_margin` < 0).

        The arrays as :meth:`apply` takes them, C-contiguous float64;
        ``screened`` the floors :func:`screen` kept of that test, if any.
        """
        u, h, infeasible = resolve_inputs(
            x, u_nom, u_prev, (self.geo, self.fixed_pairs, self._raw), (self.sqp_iterations, self.bisections),
            np.empty(0) if screened is None else screened,
        )
        return u, float(h), infeasible

    def _lowest(self, x, u, u_prev, pairs, floor) -> float:
        """Smallest row above its floor after ``u`` (m)."""
        return float(np.min(next_rows(x, u, u_prev, self.geo, pairs, ACTIVE_M)[0] - floor))


def _arrays(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    return tuple([np.ascontiguousarray(a, dtype=float) for a in arrays])
