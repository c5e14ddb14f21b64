"""One robot's reference and cost rows in a single compiled kernel.

The same computation as the readable builder
(:func:`formation_mpc.control.fidelity_terms.readable_robot_terms` over
:mod:`formation_mpc.control.reference` and :mod:`formation_mpc.control.costs`,
which stays the definition): nearest sample, look-ahead, path unlocking (the
paper's or the scripts' rule), speed boost, reference states (with the
scripts' speed floors and zero end), then the tracking, lateral, velocity (or
speed matching) rows, the registered stage terms' rows
(:mod:`formation_mpc.control.terms`, e.g. the scripts' heading row) and the
formation rows (with their dead-band) at the
first rows :func:`formation_mpc.control.layout.offsets` gives, written into
preallocated arrays. Tests check it against the readable builder at every step
of real runs.

Arguments are packed (see :func:`fill_robot_terms`): the robot's track once
per run, its navigation links and couplings per step, the settings once per
run by :func:`pack_settings`, whose slots :data:`FLOAT_SLOTS` and
:data:`INT_SLOTS` are the only place a setting's position is stated.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from formation_mpc.control.layout import offsets
from formation_mpc.control.terms import STAGE_TERMS
from formation_mpc.core.jit import njit, njit_borrowing, njit_inline
from formation_mpc.settings.schema import Settings

try:
    from numba import literal_unroll
except ImportError:  # pragma: no cover - without numba the kernels run as Python

    def literal_unroll(items: tuple) -> tuple:
        """Without numba: the tuple itself."""
        return items

# numba calls the registered writers through a tuple of compiled functions (its "first-class
# function" types; core/jit keeps numba's notice about them quiet); each call is resolved when the
# kernel compiles
STAGE_WRITERS = tuple(njit(t.write) for t in STAGE_TERMS)
"""The compiled row writers of the registered stage terms, in :data:`STAGE_TERMS` order."""

FLOAT_SLOTS: tuple[tuple[str, Callable[[Settings], float]], ...] = (
    ("dt", lambda s: s.mpc.dt),  # s
    ("ds", lambda s: s.path.ds),  # m
    ("unlock_gain", lambda s: s.strategy.unlock_curvature_gain),  # m^2
    ("boost_gain", lambda s: s.strategy.boost_gain),  # 1/s
    ("boost_cap", lambda s: s.strategy.boost_cap),  # m/s
    ("v_max", lambda s: s.limits.v_max),  # m/s
    ("w_lateral", lambda s: s.weights.lateral),
    ("w_velocity", lambda s: s.weights.velocity),
    ("w_matching", lambda s: s.weights.matching),
    ("matching_bias", lambda s: s.strategy.matching_bias),  # 1/s
    ("relax_sx", lambda s: s.formation.relax_sx),  # m
    ("relax_sy", lambda s: s.formation.relax_sy),  # m
    ("deadband_m", lambda s: s.formation.deadband_m),  # m
    ("unlock_shift_gain", lambda s: s.strategy.unlock_shift_gain),  # m
    ("reference_floor", lambda s: s.speed.reference_floor),  # m/s
    ("leader_floor", lambda s: s.speed.leader_floor),  # m/s
    *((f"q{d}", lambda s, d=d: s.weights.q[d]) for d in range(4)),
    *((f"qf{d}", lambda s, d=d: s.weights.qf[d]) for d in range(4)),
)
"""Float settings: slot name and how it is read from :class:`Settings`."""
INT_SLOTS: tuple[tuple[str, Callable[[Settings], int]], ...] = (
    ("search_window", lambda s: s.path.search_window),
    ("lookahead_measured", lambda s: s.strategy.lookahead_speed == "measured"),
    ("lookahead_max_samples", lambda s: s.strategy.lookahead_max_samples),
    ("frame_path", lambda s: s.strategy.formation_frame == "path"),
    ("unlock_samples", lambda s: s.strategy.unlock_samples),
    ("end_zero_samples", lambda s: s.speed.end_zero_samples),
    ("boost_on", lambda s: s.strategy.speed_adjust == "boost"),
    ("terminal_stage", lambda s: s.weights.terminal_stage),
    ("offset_yaw_reference", lambda s: s.formation.offset_yaw == "reference"),
    ("relax_reference_yaw", lambda s: s.formation.relax_curvature == "reference-yaw"),
    ("heading_target_reference", lambda s: s.formation.heading_target == "reference"),
    ("row_lateral", lambda s: offsets(s)["lateral"]),
    ("row_velocity", lambda s: offsets(s)["velocity"]),
    ("row_formation", lambda s: offsets(s)["formation"]),
)
"""Integer settings and the layout's first rows (the tracking block starts at row 0)."""
CFG = tuple(name for name, _ in FLOAT_SLOTS)
"""Slots of the float settings array ``cfg``."""
ICFG = tuple(name for name, _ in INT_SLOTS)
"""Slots of the integer settings array ``icfg``."""

# slot indices: compile-time constants of the kernels below, looked up by name
DT = CFG.index("dt")
DS = CFG.index("ds")
UNLOCK_GAIN = CFG.index("unlock_gain")
BOOST_GAIN = CFG.index("boost_gain")
BOOST_CAP = CFG.index("boost_cap")
V_MAX = CFG.index("v_max")
W_LATERAL = CFG.index("w_lateral")
W_VELOCITY = CFG.index("w_velocity")
W_MATCHING = CFG.index("w_matching")
MATCHING_BIAS = CFG.index("matching_bias")
RELAX_SX = CFG.index("relax_sx")
RELAX_SY = CFG.index("relax_sy")
DEADBAND = CFG.index("deadband_m")
SHIFT_GAIN = CFG.index("unlock_shift_gain")
FLOOR = CFG.index("reference_floor")
LEADER_FLOOR = CFG.index("leader_floor")
Q0 = CFG.index("q0")
QF0 = CFG.index("qf0")
WINDOW = ICFG.index("search_window")
LOOK_MEASURED = ICFG.index("lookahead_measured")
LOOK_MAX = ICFG.index("lookahead_max_samples")
FRAME_PATH = ICFG.index("frame_path")
UNLOCK_SAMPLES = ICFG.index("unlock_samples")
END_ZERO = ICFG.index("end_zero_samples")
BOOST_ON = ICFG.index("boost_on")
TERMINAL = ICFG.index("terminal_stage")
OFFSET_YAW_REF = ICFG.index("offset_yaw_reference")
RELAX_REF_YAW = ICFG.index("relax_reference_yaw")
THETA_REF = ICFG.index("heading_target_reference")
ROW_LATERAL = ICFG.index("row_lateral")
ROW_VELOCITY = ICFG.index("row_velocity")
ROW_FORMATION = ICFG.index("row_formation")


STAGE_W0 = len(CFG)
"""``cfg[STAGE_W0 + j]``: the weight of registered stage term ``j``."""
STAGE_ON = len(ICFG)
"""``icfg[STAGE_ON]``: 1 when any registered stage term is on."""
STAGE_R0 = len(ICFG) + 1
"""``icfg[STAGE_R0 + j]``: the first row of registered stage term ``j`` (-1: off)."""


def pack_settings(settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    """``(cfg, icfg)``: the settings the kernel reads, at the slots of :data:`CFG` and :data:`ICFG`.

    Then, for the registered stage terms (:data:`STAGE_TERMS`), their weights
    in ``cfg`` and, in ``icfg``, whether any is on and each one's first row.
    """
    rows = offsets(settings)
    stage_rows = [rows.get(t.name, -1) for t in STAGE_TERMS]
    cfg = np.array([read(settings) for _, read in FLOAT_SLOTS]
                   + [float(t.weight(settings)) for t in STAGE_TERMS], dtype=float)
    icfg = np.array([int(read(settings)) for _, read in INT_SLOTS]
                    + [int(max(stage_rows, default=-1) >= 0), *stage_rows], dtype=np.int64)
    return cfg, icfg


@njit_inline
def _scripts_limit(track: tuple, scripts: tuple, cfg: np.ndarray, icfg: np.ndarray) -> int:
    """The scripts' unlock limit, one sample for the whole horizon (``unlock_rule = "scripts"``).

    The leader's nearest sample less ``unlock_samples``; for a robot behind
    its leader's row, plus ``rint(offset_norm * kappa * unlock_shift_gain)`` with
    the signed centerline curvature there, at most the goal sample.
    """
    lead_nearest, offset_norm, behind = scripts[1], scripts[2], scripts[3]
    limit = max(0, lead_nearest - icfg[UNLOCK_SAMPLES])
    if behind:
        kappa = track[6][min(lead_nearest, track[6].shape[0] - 1)]
        limit = min(track[0].shape[0] - 1, limit + int(np.rint(offset_norm * kappa * cfg[SHIFT_GAIN])))
    return limit


@njit_borrowing
def _reference_indices(x: np.ndarray, track: tuple, nav: tuple, scripts: tuple, settings: tuple,
                       idx: np.ndarray) -> int:
    """Nearest sample (searched ahead of ``nav[0]``), then the look-ahead samples, unlocked, into ``idx``."""
    cfg, icfg = settings[0], settings[1]
    px, py, speed = track[0], track[1], track[3]
    center_kappa = track[6]
    start, lead_idx, lead_last, unlock_gap, has_unlock = nav[0], nav[1], nav[2], nav[3], nav[4]
    last = px.shape[0] - 1
    stop = min(last + 1, start + icfg[WINDOW] + 1)
    nearest = start
    best = np.inf
    for j in range(start, stop):
        dx = px[j] - x[0]
        dy = py[j] - x[1]
        d = dx * dx + dy * dy
        if d < best:
            best = d
            nearest = j
    v_look = x[3] if icfg[LOOK_MEASURED] else speed[nearest]
    v_look = max(v_look, 0.0)
    scripts_rule = scripts[1] >= 0
    fixed = _scripts_limit(track, scripts, cfg, icfg) if scripts_rule else 0
    for k in range(idx.shape[0]):
        ahead = int(np.rint(v_look * (k + 1) * cfg[DT] / cfg[DS]))
        i = min(nearest + min(ahead, icfg[LOOK_MAX]), last)
        if scripts_rule:
            i = min(i, max(fixed, 0))
        elif has_unlock:  # IV-F: the leader's samples less the gap, shifted forward in curves
            kappa = center_kappa[min(lead_idx[k], lead_last)]
            shift = min(cfg[UNLOCK_GAIN] * abs(kappa), unlock_gap)
            limit = lead_idx[k] - int(np.rint((unlock_gap - shift) / cfg[DS]))
            i = min(i, max(limit, 0))
        idx[k] = i
    return nearest


@njit_borrowing
def _boost(x: np.ndarray, nearest: int, track: tuple, nav: tuple, settings: tuple) -> float:
    """Speed boost (m/s) from the along-track lag behind the boost leader's offset point."""
    cfg, icfg = settings[0], settings[1]
    has_boost, boost_position, boost_offset = nav[5], nav[6], nav[7]
    if not has_boost or not icfg[BOOST_ON]:
        return 0.0
    yaw = track[5][nearest]
    c, s = np.cos(yaw), np.sin(yaw)
    tx = boost_position[0] + (c * boost_offset[0] - s * boost_offset[1])
    ty = boost_position[1] + (s * boost_offset[0] + c * boost_offset[1])
    lag = (tx - x[0]) * c + (ty - x[1]) * s
    return min(max(cfg[BOOST_GAIN] * lag, 0.0), cfg[BOOST_CAP])


@njit_borrowing
def _own_rows(x: np.ndarray, boost: float, track: tuple, nav: tuple, scripts: tuple, settings: tuple,
              out: tuple) -> None:
    """Reference states, then the tracking, lateral and velocity (or speed matching) rows.

    The reference at the samples ``idx``: headings wrapped within pi of the
    robot's, speeds boosted, capped and (the scripts) floored.
    """
    cfg, icfg = settings[0], settings[1]
    px, py, pyaw, speed, speed_cap, center_yaw = track[0], track[1], track[2], track[3], track[4], track[5]
    rows, targets, weights, _deadband, ref, idx, _path_yaw = out
    has_match, match_xy, d = scripts[4], scripts[5], nav[7]
    horizon = idx.shape[0]
    lat, vel = icfg[ROW_LATERAL], icfg[ROW_VELOCITY]
    two_pi = 2.0 * np.pi
    wrap = two_pi * np.rint((pyaw[idx[0]] - x[2]) / two_pi)
    floor, end_zero, leader_floor = cfg[FLOOR], icfg[END_ZERO], cfg[LEADER_FLOOR] if scripts[0] else 0.0
    for k in range(horizon):
        i = idx[k]
        v = min(max(min(speed[i] + boost, speed_cap[i]), speed[i]), cfg[V_MAX])
        if end_zero > 0 or floor > 0:  # the scripts' floors and zero end
            v = max(v, floor) if i < px.shape[0] - end_zero else 0.0
        if leader_floor > 0:
            v = max(v, leader_floor)
        ref[k, 0] = px[i]
        ref[k, 1] = py[i]
        ref[k, 2] = pyaw[i] - wrap
        ref[k, 3] = v
    for k in range(horizon):
        for c in range(4):
            rows[k, c, c] = 1.0
            targets[k, c] = ref[k, c]
            weights[k, c] = cfg[QF0 + c] if k == horizon - 1 else cfg[Q0 + c]
        psi = center_yaw[idx[k]]
        nx, ny = -np.sin(psi), np.cos(psi)
        rows[k, lat, 0] = nx
        rows[k, lat, 1] = ny
        targets[k, lat] = nx * ref[k, 0] + ny * ref[k, 1]
        weights[k, lat] = cfg[W_LATERAL]
        rows[k, vel, 3] = 1.0
        if has_match:  # Single-Leader.py's speed matching (control/costs.py speed_matching_terms)
            gain = cfg[BOOST_GAIN]
            rows[k, vel, 0] = gain * d[0]
            rows[k, vel, 1] = gain * d[1]
            targets[k, vel] = (ref[k, 3] + gain * (match_xy[k, 0] * d[0] + match_xy[k, 1] * d[1])
                               + cfg[MATCHING_BIAS] * np.hypot(d[0], d[1]))
            weights[k, vel] = cfg[W_MATCHING]
        else:
            targets[k, vel] = ref[k, 3]
            weights[k, vel] = cfg[W_VELOCITY]


@njit_borrowing
def _stage_term_rows(track: tuple, settings: tuple, out: tuple) -> None:
    """Every registered stage term that is on: its writer at its first row, every stage.

    The path's heading at the reference samples is gathered into ``out[6]`` first.
    """
    rows, targets, weights, _deadband, ref, idx, path_yaw = out
    cfg, icfg = settings[0], settings[1]
    for k in range(idx.shape[0]):
        path_yaw[k] = track[5][idx[k]]
    j = 0
    for write in literal_unroll(STAGE_WRITERS):
        r = icfg[STAGE_R0 + j]
        if r >= 0:
            for k in range(idx.shape[0]):
                write(k, ref, path_yaw, cfg[STAGE_W0 + j], r, rows, targets, weights)
        j += 1


@njit_borrowing
def _formation_rows(x: np.ndarray, track: tuple, coupling: tuple, settings: tuple, out: tuple) -> None:
    """One group of x, y, theta rows per coupling (eqs. 16-18), relaxed and rotated offsets, dead-band."""
    cfg, icfg = settings[0], settings[1]
    center_yaw, center_kappa = track[5], track[6]
    other_pred, other_idx, other_last, rel_offset, coupling_w = coupling
    rows, targets, weights, deadband, ref, idx, _path_yaw = out
    last = track[0].shape[0] - 1
    two_pi = 2.0 * np.pi
    # settings read once: the loops below store into arrays the compiler cannot tell apart from them
    yaw_ref, kappa_ref, frame_path, theta_ref = (icfg[OFFSET_YAW_REF] != 0, icfg[RELAX_REF_YAW] != 0,
                                                 icfg[FRAME_PATH] != 0, icfg[THETA_REF] != 0)
    sx, sy, band, dt, first = cfg[RELAX_SX], cfg[RELAX_SY], cfg[DEADBAND], cfg[DT], icfg[ROW_FORMATION]
    horizon = idx.shape[0]
    for c_i in range(other_pred.shape[0]):
        theta_wrap = two_pi * np.rint((other_pred[c_i, 1, 2] - x[2]) / two_pi)
        r = first + 3 * c_i
        for k in range(horizon):
            mid = min((idx[k] + min(other_idx[c_i, k], other_last[c_i])) // 2, last)
            yaw = ref[k, 2] if yaw_ref else center_yaw[mid]
            kappa = center_kappa[mid]
            if kappa_ref:  # the scripts: from consecutive reference headings, 0 at the last step
                kappa = (ref[k + 1, 2] - ref[k, 2]) / (ref[k, 3] * dt + 1e-3) if k < horizon - 1 else 0.0
            along = rel_offset[c_i, 0] * (1.0 + kappa * sx)
            lateral = rel_offset[c_i, 1] * (1.0 + kappa * sy)
            c, s = np.cos(yaw), np.sin(yaw)
            tx = other_pred[c_i, k + 1, 0] + (c * along - s * lateral)
            ty = other_pred[c_i, k + 1, 1] + (s * along + c * lateral)
            if frame_path:
                rows[k, r, 0], rows[k, r, 1] = c, s
                rows[k, r + 1, 0], rows[k, r + 1, 1] = -s, c
                targets[k, r] = c * tx + s * ty
                targets[k, r + 1] = -s * tx + c * ty
            else:
                rows[k, r, 0] = 1.0
                rows[k, r + 1, 1] = 1.0
                targets[k, r] = tx
                targets[k, r + 1] = ty
            rows[k, r + 2, 2] = 1.0
            targets[k, r + 2] = ref[k, 2] if theta_ref else other_pred[c_i, k + 1, 2] - theta_wrap
            for d in range(3):
                weights[k, r + d] = coupling_w[c_i, d]
            deadband[k, r] = band
            deadband[k, r + 1] = band


@njit_borrowing
def fill_terms(x: np.ndarray, track: tuple, nav: tuple, coupling: tuple, settings: tuple, out: tuple,
               scripts: tuple | None = None) -> int:
    """Fill one robot's reference and state terms; return its nearest sample.

    Parameters
    ----------
    x : ndarray, shape (4,)
        Measured state.
    track : tuple
        ``(px, py, pyaw, speed, speed_cap)`` of the robot's own path (it ends
        at sample ``len(px) - 1``), then the centerline's ``(yaw, curvature)``.
    nav : tuple
        ``(start, lead_idx (T,), lead_last, unlock_gap, has_unlock,
        has_boost, boost_position (2,), boost_offset (2,))``.
    coupling : tuple
        ``(other_pred (K, T + 1, 4), other_idx (K, T), other_last (K,),
        rel_offset (K, 2), weights (K, 3))``.
    settings : tuple
        ``(cfg, icfg)`` from :func:`pack_settings`.
    out : tuple
        ``(rows (T, m, 4), targets, weights, deadband (T, m), ref (T, 4), idx (T,),
        path_yaw (T,))``, ``m = term_rows(K, settings)``; ``path_yaw`` is scratch
        (the path's heading at the samples, for the stage terms' writers).
    scripts : tuple, optional
        The scripts' per-robot links, ``(front, lead_nearest, offset_norm,
        behind, has_match, match_xy (T, 2))``: whether the robot is in the front
        row (``speed.leader_floor``), its unlock leader's nearest sample this
        step under ``unlock_rule = "scripts"`` (-1: the paper's rule from
        ``nav``), its distance from the formation centre (m) and whether it is
        behind its leader's row (the scripts' shift), and under ``speed_adjust
        = "matching"`` whether it has a leader to match and that leader's
        predicted positions (m) (the offset to it is ``nav[7]``). None (the
        team step): none of them.
    """
    rows, _targets, weights, deadband, ref, idx, _path_yaw = out
    if scripts is None:  # decided when compiled: no per-robot links (ref stands in, never read)
        links = (False, -1, 0.0, False, False, ref)
    else:
        links = scripts
    nearest = _reference_indices(x, track, nav, links, settings, idx)
    boost = _boost(x, nearest, track, nav, settings)
    rows[:] = 0.0
    deadband[:] = 0.0
    _own_rows(x, boost, track, nav, links, settings, out)
    if settings[1][STAGE_ON]:  # a registered stage term is on
        _stage_term_rows(track, settings, out)
    _formation_rows(x, track, coupling, settings, out)
    if not settings[1][TERMINAL]:  # the scripts: only the tracking rows weigh x_T
        weights[idx.shape[0] - 1, 4:] = 0.0
    return nearest


fill_robot_terms = fill_terms
"""The team step's name of :func:`fill_terms` (called without ``scripts``)."""
