"""One robot's cost terms, readable (numpy): the definition the compiled builder is tested against.

:func:`readable_robot_terms` implements the paper's equations, and the
mechanisms of the authors' published scripts (``Single-Leader.py``,
``Dual-Leader.py``) that the equations do not say, each a setting (see
``docs/fidelity.md``); with all of them at their defaults it is the paper's
builder:

========================================  ==========================================
setting                                   what the scripts do
========================================  ==========================================
``strategy.unlock_rule = "scripts"``      one unlock limit, leader's nearest - 4, signed shift
``strategy.speed_adjust``                 ``"matching"`` row (single) / ``"none"`` (dual)
``strategy.peer_prediction``              robot 0 reads robot 1's unshifted last prediction
``speed.reference_floor/leader_floor``    reference speed floors (dual: 1.0, front 2.5 m/s)
``speed.end_zero_samples``                reference speed 0 over the last 5 samples
``weights.heading``                       an extra ``(theta - theta_ref)^2`` row
``weights.terminal_stage = false``        stage rows on ``x_1 .. x_{T-1}`` only
``formation.offset_yaw = "reference"``    offsets turned by the robot's own reference yaw
``formation.relax_curvature``             curvature from consecutive reference yaws
``formation.heading_target``              formation heading row against own reference yaw
========================================  ==========================================

Runs build the terms with the compiled twin
(:func:`formation_mpc.control.terms_kernel.fill_terms`, every option above); the
whole-team compiled step takes the options that need no per-robot links
(:func:`core_supports_terms`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_mpc.control.costs import (
    formation_terms,
    lateral_terms,
    speed_matching_terms,
    tracking_terms,
    velocity_terms,
)
from formation_mpc.control.layout import term_rows
from formation_mpc.control.reference import (
    adjusted_reference_speed,
    along_track_lag,
    progress_index,
    reference_indices,
    reference_states,
    reference_yaw_curvature,
    scripts_unlock_limit,
    speed_boost,
    unlock_limits,
)
from formation_mpc.control.terms import enabled_terms
from formation_mpc.qp import StateTerms
from formation_mpc.settings.schema import Settings
from formation_mpc.world.formation import path_to_global, relax_offset

if TYPE_CHECKING:  # pragma: no cover
    from formation_mpc.control.team import TeamPlanner

# the settings of the scripts' mechanisms this builder reads
FIDELITY_TERM_FIELDS: tuple[tuple[str, str], ...] = (
    ("strategy", "unlock_rule"),
    ("strategy", "speed_adjust"),
    ("strategy", "peer_prediction"),
    ("speed", "reference_floor"),
    ("speed", "leader_floor"),
    ("speed", "end_zero_samples"),
    ("weights", "heading"),
    ("weights", "terminal_stage"),
    ("formation", "offset_yaw"),
    ("formation", "relax_curvature"),
    ("formation", "heading_target"),
)


def uses_fidelity_terms(settings: Settings) -> bool:
    """True when one of :data:`FIDELITY_TERM_FIELDS` differs from its default."""
    defaults = Settings()
    return any(
        getattr(getattr(settings, sec), name) != getattr(getattr(defaults, sec), name)
        for sec, name in FIDELITY_TERM_FIELDS
    )


def core_supports_terms(settings: Settings) -> bool:
    """True when the compiled team step builds these terms: no option needs per-robot links or extra rows.

    The team step hands the term kernel the paper's links only and sizes the
    rows for the default layout, so the scripts' unlock rule, speed matching,
    the previous peer prediction, the front-row speed floor and a stage term
    switched on beyond the defaults (the heading row) run robot by robot
    (still with the compiled term builder).
    """
    st = settings.strategy
    return (st.unlock_rule == "gap" and st.speed_adjust != "matching" and st.peer_prediction == "shifted"
            and settings.speed.leader_floor == 0 and term_rows(0, settings) == term_rows(0))


def _unlock_limit(sim: TeamPlanner, i: int, leader: int | None) -> np.ndarray | None:
    """Furthest reference sample of robot ``i`` at each horizon step (IV-F), or None."""
    if leader is None:
        return None
    sc, s = sim.scenario, sim.settings
    st = s.strategy
    horizon = s.mpc.horizon
    if st.unlock_rule == "scripts":
        lead = int(sim.nearest[leader])
        kappa = float(sc.centerline.curvature[min(lead, len(sc.centerline) - 1)])
        offsets = sc.formation.offsets
        norm = float(np.hypot(*(offsets[i] - offsets.mean(axis=0))))
        behind = bool(offsets[i, 0] < offsets[leader, 0] - 1e-6)
        limit = scripts_unlock_limit(
            lead, kappa, norm, st.unlock_samples, st.unlock_shift_gain, behind, sc.tracks[i].last_index
        )
        return np.full(horizon, limit, dtype=int)
    lead_idx = sim.shared.indices[leader]
    track = sc.tracks[leader]
    return unlock_limits(
        lead_idx,
        track.center_curvature[np.minimum(lead_idx, track.last_index)],
        sim.unlock_gap(i, leader),
        st.unlock_curvature_gain,
        s.path.ds,
    )


def _boost(sim: TeamPlanner, i: int, nearest: int) -> float:
    """IV-E's speed boost of robot ``i`` (m/s); 0 unless ``speed_adjust = "boost"``."""
    s = sim.settings
    leader = sim.graph.boost_leader.get(i)
    if leader is None or s.strategy.speed_adjust != "boost":
        return 0.0
    sc = sim.scenario
    yaw = float(sc.tracks[i].center_yaw[nearest])
    rel = sc.formation.relative_offset(i, leader)[None, :]
    offset = path_to_global(rel, np.array([yaw]))[0]
    lag = along_track_lag(sim.measured[i, :2], sim.measured[leader, :2] + offset, yaw)
    return speed_boost(lag, s.strategy.boost_gain, s.strategy.boost_cap)


def _prediction_of(sim: TeamPlanner, i: int, other: int) -> np.ndarray:
    """The prediction of ``other`` that robot ``i`` reads (T + 1, 4)."""
    order = sim.graph.solve_order
    solved_before = other in order and i in order and order.index(other) < order.index(i)
    previous = getattr(sim, "previous_predictions", None)
    if sim.settings.strategy.peer_prediction == "previous" and not solved_before and previous is not None:
        return previous[other]
    return sim.shared.predictions[other]


def _speed_terms(sim: TeamPlanner, i: int, ref: np.ndarray) -> StateTerms:
    """The velocity row: plain tracking, or Single-Leader.py's speed matching."""
    s = sim.settings
    w = s.weights
    leader = sim.graph.boost_leader.get(i)
    if s.strategy.speed_adjust == "matching" and leader is not None:
        return speed_matching_terms(
            _prediction_of(sim, i, leader)[1:, :2],
            sim.scenario.formation.relative_offset(i, leader),
            ref[:, 3], s.strategy.boost_gain, s.strategy.matching_bias, w.matching,
        )
    return velocity_terms(ref[:, 3], w.velocity)


def _formation_parts(sim: TeamPlanner, i: int, ref: np.ndarray, idx: np.ndarray) -> list[StateTerms]:
    """Formation terms of robot ``i`` against each robot it couples to (eqs. 16-18, 20-21)."""
    sc, s = sim.scenario, sim.settings
    fo = s.formation
    track = sc.tracks[i]
    x = sim.measured[i]
    parts = []
    for c in sim.couplings_of(i):
        other = _prediction_of(sim, i, c.other)
        # the pair's chord is oriented like the path midway between the two robots
        mid = (idx + np.minimum(sim.shared.indices[c.other], sc.tracks[c.other].last_index)) // 2
        mid = np.minimum(mid, track.last_index)
        yaw = track.center_yaw[mid] if fo.offset_yaw == "midpoint" else ref[:, 2]
        if fo.relax_curvature == "path":
            kappa = track.center_curvature[mid]
        else:
            kappa = reference_yaw_curvature(ref[:, 2], ref[:, 3], s.mpc.dt)
        relaxed = relax_offset(sc.formation.relative_offset(i, c.other), kappa, fo.relax_sx, fo.relax_sy)
        target_xy = other[1:, :2] + path_to_global(relaxed, yaw)
        if fo.heading_target == "leader":
            theta = other[1:, 2]
            theta = theta - 2.0 * np.pi * np.round((theta[0] - x[2]) / (2.0 * np.pi))
        else:
            theta = ref[:, 2]
        frame = yaw if s.strategy.formation_frame == "path" else None
        parts.append(
            formation_terms(target_xy, theta, c.w_x, c.w_y, c.w_theta, frame, deadband_m=fo.deadband_m)
        )
    return parts


def readable_robot_terms(sim: TeamPlanner, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
    """Cost terms, reference states (T, 4) and reference samples (T,) of robot ``i`` now.

    The steps, each with its scripts option: nearest
    sample, unlock limit, reference samples, reference states (boost,
    floors, zero end), then the tracking, lateral, velocity (or matching),
    heading and formation rows; with ``weights.terminal_stage = false``
    every row but the tracking ones is switched off at ``x_T``. The rows
    follow :func:`formation_mpc.control.layout.term_blocks`.
    """
    sc, s = sim.scenario, sim.settings
    st = s.strategy
    track = sc.tracks[i]
    x = sim.measured[i]
    sim.nearest[i] = progress_index(track, x[:2], int(sim.nearest[i]), s.path.search_window)
    nearest = int(sim.nearest[i])
    speed = x[3] if st.lookahead_speed == "measured" else track.speed[nearest]
    limit = _unlock_limit(sim, i, sim.graph.unlock_leader.get(i))
    idx = reference_indices(
        nearest, float(speed), s.mpc.horizon, s.mpc.dt, s.path.ds,
        st.lookahead_max_samples, track.last_index, limit,
    )
    ref = reference_states(track, idx, float(x[2]), _boost(sim, i, nearest), s.limits.v_max)
    front = i in sc.formation.front_row()
    sp = s.speed
    ref[:, 3] = adjusted_reference_speed(
        ref[:, 3], idx, len(track.path), sp.reference_floor, sp.end_zero_samples,
        sp.leader_floor if front else 0.0,
    )
    w = s.weights
    stage = [
        lateral_terms(ref, track.center_yaw[idx], w.lateral),
        _speed_terms(sim, i, ref),
    ]
    path_yaw = track.center_yaw[idx]
    stage += [term.readable(ref, path_yaw, term.weight(s)) for term in enabled_terms(s)]
    stage += _formation_parts(sim, i, ref, idx)
    if not w.terminal_stage:
        for part in stage:
            part.weights[-1] = 0.0
    return StateTerms.stack([tracking_terms(ref, np.asarray(w.q), np.asarray(w.qf)), *stage]), ref, idx
