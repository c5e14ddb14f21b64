"""The simulation loop's compiled kernels against the readable numpy they replace, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.core.sim_kernels import (
    add_gap,
    expect_speeds,
    plan_totals,
    team_scan,
    team_step_states,
)
from formation_mpc.world.model import step

RNG = np.random.default_rng(20261215)


def _states(n: int) -> np.ndarray:
    return RNG.normal(size=(n, 4)) * np.array([5.0, 5.0, 8.0, 1.5])


@pytest.mark.parametrize("n", [1, 4, 33])
def test_the_plant_step_is_the_models_step_bit_for_bit(n: int) -> None:
    for _ in range(50):
        state, inputs = _states(n), RNG.normal(size=(n, 2))
        out = np.full((n, 4), np.nan)
        team_step_states(state, inputs, 0.05, out)
        assert np.array_equal(out, step(state, inputs, 0.05))
        in_place = state.copy()
        team_step_states(in_place, inputs, 0.05, in_place)
        assert np.array_equal(in_place, out)


def _scan_numpy(state, first, second, touch, nominal, gaps):
    """The monitor's checks as they read in numpy: argmin/argmax take the first on ties."""
    d = np.hypot(state[first, 0] - state[second, 0], state[first, 1] - state[second, 1])
    clear, stretch = d - touch, d - nominal
    lost = gaps.sum(axis=0)
    p, q, r = int(np.argmin(clear)), int(np.argmax(stretch)), int(np.argmax(lost))
    return p, clear[p], q, stretch[q], r, lost[r], float(np.max(np.abs(state[:, 3])))


@pytest.mark.parametrize("n", [2, 4, 9])
def test_the_team_scan_is_numpys_argmin_argmax_and_sum(n: int) -> None:
    first, second = (a.astype(int) for a in np.triu_indices(n, 1))
    for _ in range(50):
        state = _states(n)
        touch = RNG.uniform(0.5, 1.0, first.size)
        nominal = RNG.uniform(1.0, 3.0, first.size)
        gaps = RNG.normal(size=(int(RNG.integers(1, 12)), n)) * 0.1
        got = team_scan(state, first, second, touch, nominal, gaps)
        assert tuple(got) == _scan_numpy(state, first, second, touch, nominal, gaps)


def test_the_scan_takes_the_first_pair_and_robot_on_ties_and_a_nan_speed_as_moving() -> None:
    state = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0]])
    first, second = np.array([0, 1, 0]), np.array([1, 2, 2])
    got = team_scan(state, first, second, np.full(3, 0.5), np.array([2.0, 2.0, 3.0]), np.zeros((3, 3)))
    assert (got[0], got[2], got[4]) == (0, 0, 0)
    state[1, 3] = np.nan
    assert team_scan(state, first, second, np.ones(3), np.ones(3), np.zeros((1, 3)))[6] == np.inf


def test_the_monitor_bookkeeping_is_numpys() -> None:
    measured, applied = _states(5), RNG.normal(size=(5, 2))
    expected = np.empty(5)
    expect_speeds(expected, measured, applied, 0.05)
    assert np.array_equal(expected, measured[:, 3] + applied[:, 0] * 0.05)
    gaps = np.zeros((3, 5))
    later = _states(5)
    add_gap(gaps, 2, expected, later)
    assert np.array_equal(gaps[2], expected - later[:, 3])
    assert not gaps[:2].any()


def test_the_plan_totals_are_numpys_sums() -> None:
    iterations = RNG.integers(0, 6, 7)
    failures = RNG.integers(0, 3, 7)
    fallback = RNG.integers(0, 3, 7)
    fallbacks = np.zeros(7, dtype=bool)
    times = np.zeros(7)
    got = plan_totals((iterations, failures, fallback, fallbacks, times), 2.5e-5)
    assert got == (iterations.sum(), failures.sum())
    assert np.array_equal(fallbacks, fallback > 0)
    assert np.all(times == 2.5e-5)


@pytest.mark.parametrize("rows, cols, spacing", [(2, 2, 0.5), (3, 2, 0.5), (7, 5, 0.37)])
def test_the_monitor_watches_the_formations_pairs_at_their_nominal_distances(rows, cols, spacing) -> None:
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.monitor import TeamMonitor
    from formation_mpc.world.bodies import contact_distances
    from formation_mpc.world.formation import grid_formation

    s = resolve_settings("dual", None, [])
    formation = grid_formation(rows, cols, spacing)
    radii = np.linspace(0.1, 0.2, formation.size)
    monitor = TeamMonitor(formation, radii, s.faults, s.mpc.dt)
    pairs = formation.all_pairs
    assert monitor.pairs == pairs
    assert np.array_equal(monitor.nominal, [formation.nominal_distance(i, j) for i, j in pairs])
    assert np.array_equal(monitor.touch, [contact_distances(radii)[i, j] for i, j in pairs])
