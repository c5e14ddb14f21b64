"""Separation rows: the half-plane geometry, dense against CVXPY on real problems, what they keep apart."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formation_mpc.control.separation import ACTIVATION_M, candidate_pairs, separation_rows
from formation_mpc.qp.cvxpy_ import CvxpyBackend
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario


def test_half_plane_through_the_midpoint_moved_half_the_distance() -> None:
    own = np.array([[0.0, 0.0], [0.0, 0.0]])
    others = np.array([[[1.0, 0.0], [0.0, 2.0]]])  # stage 1: 1 m along +x; stage 2: 2 m along +y
    rows = separation_rows(own, others, min_distance_m=0.4, activation_m=2.0)
    # stage 1: normal (-1, 0), midpoint (0.5, 0): -(-1) x <= -(-0.5) - 0.2, i.e. x <= 0.3
    np.testing.assert_allclose(rows.rows[0, 0], [1.0, 0.0, 0.0, 0.0])
    assert rows.upper[0, 0] == pytest.approx(0.3)
    # stage 2: y <= 1 - 0.2
    np.testing.assert_allclose(rows.rows[1, 0], [0.0, 1.0, 0.0, 0.0])
    assert rows.upper[1, 0] == pytest.approx(0.8)
    # a point meeting its row is at least d / 2 from the bisector: two such points are d apart
    assert rows.excess(np.array([[0.3, 0.0, 0, 0], [0.0, 0.8, 0, 0]])).max() == 0.0
    assert rows.excess(np.array([[0.31, 0.0, 0, 0], [0.0, 0.8, 0, 0]]))[0, 0] == pytest.approx(0.01)


def test_rows_only_where_the_predictions_come_close() -> None:
    own = np.zeros((3, 2))
    others = np.array([[[0.3, 0.0], [0.5, 0.0], [0.9, 0.0]]])
    rows = separation_rows(own, others, min_distance_m=0.35)
    present = rows.upper[:, 0] < 1e30
    np.testing.assert_array_equal(present, np.array([0.3, 0.5, 0.9]) < 0.35 + ACTIVATION_M)


def test_candidate_pairs_are_the_robots_within_the_radius() -> None:
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 10, (60, 2))
    near = candidate_pairs(pos, 1.5)
    dist = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
    for i in range(60):
        want = np.flatnonzero((dist[i] < 1.5) & (np.arange(60) != i))
        np.testing.assert_array_equal(near[i], want)


def _min_gap(states: np.ndarray) -> float:
    pos = states[:, :, :2]
    n = pos.shape[1]
    return min(float(np.min(np.hypot(*(pos[:, i] - pos[:, j]).T))) for i in range(n) for j in range(i + 1, n))


def _run(avoidance: bool, keep: bool = False, duration_s: float | None = None, safety_filter: bool = True):  # noqa: ANN202
    flags = [f"safety.avoidance={str(avoidance).lower()}", f"safety.filter={str(safety_filter).lower()}"]
    settings = resolve_settings("dual", None, flags)
    sim = Simulation(build_scenario(settings, "turn"), duration_s=duration_s)
    for c in sim.controllers:
        c.keep_problems = keep
    return sim, sim.run()


def test_dense_agrees_with_cvxpy_on_problems_whose_separation_rows_bind() -> None:
    sim, _ = _run(True, keep=True, duration_s=9.0)
    with_rows = [p for c in sim.controllers for p in c.problems if p.inequalities is not None]
    assert len(with_rows) > 20
    oracle, dense = CvxpyBackend(), DenseBackend()
    binding = 0
    for p in with_rows[:: max(1, len(with_rows) // 12)]:
        expected, got = oracle.solve(p), dense.solve(p)
        assert expected.ok and got.ok
        np.testing.assert_allclose(got.u, expected.u, rtol=0, atol=1e-5)
        free = dense.solve(replace(p, inequalities=None))
        binding += int(np.max(np.abs(free.u - got.u)) > 1e-6)
    assert binding > 0


def test_separation_keeps_the_dual_turn_apart_where_it_was_squeezed() -> None:
    d = 2 * 0.15 + 0.05
    # the safety filter off in both: what the rows alone do
    _, off = _run(False, safety_filter=False)
    _, on = _run(True, safety_filter=False)
    assert off.outcome == "collision" and on.outcome == "goal"
    assert _min_gap(off.states) < 0.25  # without the rows two robots come within 0.2 m: their bodies touch
    assert _min_gap(on.states) >= d - 1e-3
