"""Run metrics: formation deviation, tracking error, time to goal, solver statistics.

Definitions (all distances in m):

* formation deviation at a step, for a side pair ``(i, j)``:
  ``| ||p_i - p_j|| - d_ij |`` with ``d_ij`` the pair's nominal distance
  (0.5 m for the paper's square); mean and max over every step after the
  start and every side pair (the paper's Table III);
* tracking error: distance of the formation centroid (mean robot position)
  from the centerline polyline, mean and max over the same steps;
* shape error: the same over every pair, sides and diagonals, each against its
  own nominal distance; the payload margin is a tolerance minus its maximum;
* minimum pair distance: smallest distance between any two robots at any
  recorded time;
* time to goal: simulated time when every robot was within the goal
  tolerance of its own path end and slower than the stop speed.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from formation_mpc.sim.pair_chunks import (
    CHUNK_BYTES,
    all_pair_index,
    chunk_steps,
    chunked_sum,
    distances,
    step_chunks,
)
from formation_mpc.sim.safety_metrics import safety_metrics
from formation_mpc.world.formation import Formation
from formation_mpc.world.path import Path, distance_to_polyline


def pair_distances(positions: np.ndarray, pairs: tuple[tuple[int, int], ...]) -> np.ndarray:
    """Distance of each pair at each time: positions (S, n, 2) -> (S, len(pairs))."""
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    return distances(positions, i, j)


def formation_deviation(positions: np.ndarray, formation: Formation) -> np.ndarray:
    """``| d_ij - nominal_ij |`` of every side pair at each time (S, pairs), m."""
    return np.abs(pair_distances(positions, formation.side_pairs) - _side_nominal(formation))


def _nominal(offsets: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Nominal distance of each pair ``(first[p], second[p])`` (m): each ``Formation.nominal_distance``."""
    gap = offsets[first] - offsets[second]
    return np.hypot(gap[:, 0], gap[:, 1])


def _side_nominal(formation: Formation) -> np.ndarray:
    """Nominal distance of each side pair (m)."""
    return np.array([formation.nominal_distance(i, j) for i, j in formation.side_pairs])


def shape_error(positions: np.ndarray, formation: Formation) -> np.ndarray:
    """``| d_ij - nominal_ij |`` of every pair, sides and diagonals, at each time (S, pairs), m.

    Four side lengths can all be right while the square shears into a rhombus;
    the diagonals see that.
    """
    pairs = formation.all_pairs
    nominal = np.array([formation.nominal_distance(i, j) for i, j in pairs])
    return np.abs(pair_distances(positions, pairs) - nominal)


def shape_error_stats(
    positions: np.ndarray, formation: Formation, budget_bytes: int = CHUNK_BYTES
) -> tuple[float, float]:
    """Mean and max of :func:`shape_error` over every time and pair (m), in the memory of one chunk.

    The positions (S, n, 2) are taken a chunk of times at a time
    (:mod:`formation_mpc.sim.pair_chunks`, ``budget_bytes`` per chunk); the
    values are those of ``np.mean`` and ``np.max`` of the full array, bit for bit.
    """
    first, second = all_pair_index(formation.size)
    blocks = (
        distances(positions[rows], first, second)
        for rows in step_chunks(positions.shape[0], first.size, budget_bytes)
    )
    return _shape_stats(blocks, formation, positions.shape[0], budget_bytes)


def _shape_stats(
    blocks: Iterator[np.ndarray], formation: Formation, steps: int, budget_bytes: int
) -> tuple[float, float]:
    """Mean and max shape error (m) of consecutive blocks of all-pair distances (times, pairs) (m)."""
    first, second = all_pair_index(formation.size)
    pairs_ij = zip(first.tolist(), second.tolist(), strict=True)
    nominal = np.array([formation.nominal_distance(i, j) for i, j in pairs_ij])
    pairs = first.size
    highs: list[float] = []

    def errors():
        for block in blocks:
            err = np.abs(block - nominal)
            highs.append(np.max(err))
            yield err

    total = chunked_sum(errors(), steps * pairs, chunk_steps(pairs, budget_bytes) * pairs)
    return float(total / (steps * pairs)), float(np.max(highs))


def tracking_error(positions: np.ndarray, centerline: Path) -> np.ndarray:
    """Distance of the formation centroid from the centerline at each time (S,), m."""
    return distance_to_polyline(centerline, positions.mean(axis=1))


def min_pair_distance(positions: np.ndarray, budget_bytes: int = CHUNK_BYTES) -> float:
    """Smallest distance between any two robots at any time (m), a chunk of times at a time."""
    first, second = all_pair_index(positions.shape[1])
    lows = [
        np.min(distances(positions[rows], first, second))
        for rows in step_chunks(positions.shape[0], first.size, budget_bytes)
    ]
    return float(np.min(lows))


def control_effort(inputs: np.ndarray) -> float:
    """Summed absolute input change ``sum |a_k - a_{k-1}| + |omega_k - omega_{k-1}|`` over robots and steps.

    In m/s^2 plus rad/s; the dead-band is meant to lower it.
    """
    if inputs.shape[0] < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(inputs, axis=0))))


def summarize(
    positions: np.ndarray,
    formation: Formation,
    centerline: Path,
    payload_tolerance_m: float = 0.1,
) -> dict[str, float]:
    """Geometric metrics of a trajectory (S + 1, n, 2); the first (start) row is skipped.

    ``payload_margin_m`` is ``payload_tolerance_m`` minus the largest shape
    error: negative when the formation distorted beyond what the payload tolerates.
    """
    moving = positions[1:] if positions.shape[0] > 1 else positions
    first, second = all_pair_index(formation.size)
    if positions.shape[0] <= chunk_steps(first.size):
        # the whole run is one chunk: every pair's distance once, the side pairs' and the
        # minimum taken from it (the same numbers, bit for bit, as the functions above)
        every = distances(positions, first, second)
        rows = every[1:] if positions.shape[0] > 1 else every
        n = formation.size
        # the column of pair (i, j), i < j, in combinations order
        ordered = (sorted(pair) for pair in formation.side_pairs)
        sides = [i * (2 * n - i - 1) // 2 + j - i - 1 for i, j in ordered]
        nominal = _nominal(formation.offsets, first, second)
        dev = np.abs(rows[:, sides] - nominal[sides])
        err = np.abs(rows - nominal)
        # chunked_sum of one block is np.add.reduce of it, raveled (_shape_stats)
        shape_mean, shape_max = float(np.add.reduce(err.ravel())) / err.size, float(np.max(err))
        closest = float(np.min(every))
    else:
        dev = formation_deviation(moving, formation)
        shape_mean, shape_max = shape_error_stats(moving, formation)
        closest = min_pair_distance(positions)
    track = tracking_error(moving, centerline)
    return {
        "formation_deviation_mean_m": float(np.mean(dev)),
        "formation_deviation_max_m": float(np.max(dev)),
        "shape_error_mean_m": shape_mean,
        "shape_error_max_m": shape_max,
        "payload_tolerance_m": float(payload_tolerance_m),
        "payload_margin_m": float(payload_tolerance_m - shape_max),
        "tracking_error_mean_m": float(np.mean(track)),
        "tracking_error_max_m": float(np.max(track)),
        "min_pair_distance_m": closest,
    }


def _time_in(log, mode: str, dt: float) -> float:
    if log.modes is None:
        return 0.0
    return round(float(np.sum(log.modes == mode)) * dt, 9)


def run_metrics(log, scenario, backend: str) -> dict[str, object]:
    """The ``metrics.json`` mapping of a run (see the CLI contract)."""
    s = scenario.settings
    geometric = summarize(
        log.states[:, :, :2], scenario.formation, scenario.centerline, s.formation.payload_tolerance_m
    )
    sim_time = round(float(log.steps * s.mpc.dt), 9)
    qp_us = log.qp_times_s * 1e6
    step_us = log.step_times_s * 1e6
    out: dict[str, object] = {
        "strategy": s.strategy.name,
        "path": scenario.name,
        "backend": backend,
        "robots": scenario.formation.size,
        "outcome": log.outcome,
        "abort_reason": log.abort_reason,
        "reached_goal": log.outcome == "goal",
        "time_to_goal_s": log.time_to_goal_s,
        "goal_reached_s": log.goal_reached_s,
        "sim_time_s": sim_time,
        "steps": log.steps,
        **geometric,
        "control_effort": control_effort(log.inputs),
        "solver_failures": int(np.sum(log.fallbacks)),
        "qp_failures": int(log.qp_failures),
        "qp_solves": int(qp_us.size),
        "solve_time_median_us": float(np.median(qp_us)) if qp_us.size else None,
        "robot_step_time_median_us": float(np.median(step_us)) if step_us.size else None,
        "iterations_mean": float(np.mean(log.iterations)) if log.steps else 0.0,
        "time_in_single_s": _time_in(log, "single", s.mpc.dt),
        "time_in_dual_s": _time_in(log, "dual", s.mpc.dt),
        "mode_switches": int(log.mode_switches),
        "wall_time_s": float(log.wall_time_s),
        "realtime_factor": float(sim_time / log.wall_time_s) if log.wall_time_s > 0 else None,
    }
    out.update(safety_metrics(log, scenario))
    return out
