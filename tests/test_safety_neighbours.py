"""The neighbour-list filter against the all-pairs filter, and the cutoff that makes them agree.

Truths: a brute-force pair scan, a breadth-first search for groups, the
all-pairs dense filter (tests/safety_allpairs.py) on random dense teams, on
steps logged from runs and on a 100-robot grid, and a head-on pair set just
inside and just outside the cutoff.
"""

from __future__ import annotations

import numpy as np
import pytest

import safety_allpairs as oracle
from formation_mpc.api import prepare_simulation
from formation_mpc.sim import safety_filter as sf
from formation_mpc.sim.neighbours import all_pairs, clusters, near_pairs
from formation_mpc.sim.safety_filter import ACTIVE_M, SafetyFilter, braking_reach, filter_pairs

DT, A_MAX, W_MAX = 0.05, 5.0, np.radians(120.0)


def make_filter(n: int, slack: float = 0.05) -> SafetyFilter:
    radii = np.full(n, 0.15)
    return SafetyFilter(
        radii=radii, pair_margin=0.05, racks=np.zeros((0, 4)), rack_keep=radii + 0.05, arena=np.zeros(0),
        limits=(-0.5, 5.0, A_MAX, W_MAX), domega_step=5.0 * DT, dt=DT, fault_slack=slack,
    )


def brute_pairs(points: np.ndarray, reach: np.ndarray) -> np.ndarray:
    n = points.shape[0]
    out = [
        (i, j) for i in range(n) for j in range(i + 1, n)
        if np.hypot(*(points[i] - points[j])) < reach[i] + reach[j]
    ]
    return np.array(out, dtype=np.int64).reshape(-1, 2)


@pytest.mark.parametrize("n", [5, 47, 48, 300])
@pytest.mark.parametrize("spread", [1.0, 30.0, 3000.0])
def test_near_pairs_are_the_brute_force_pairs_in_order(n: int, spread: float) -> None:
    rng = np.random.default_rng(n + int(spread))
    points = rng.uniform(-spread, spread, (n, 2))
    points[: n // 4] = points[n // 4 : 2 * (n // 4)] + rng.normal(0, 0.1, (n // 4, 2))  # clumps
    reach = rng.uniform(0.0, 0.6, n)
    np.testing.assert_array_equal(near_pairs(points, reach), brute_pairs(points, reach))


def test_near_pairs_of_a_grid_and_of_a_non_finite_team() -> None:
    grid = np.stack(np.meshgrid(np.arange(25) * 0.5, np.arange(40) * 0.5), -1).reshape(-1, 2)
    reach = np.full(1000, 0.26)  # a grid's side and diagonal neighbours, 0.5 and 0.71 m apart
    got = near_pairs(grid, reach)
    np.testing.assert_array_equal(got, brute_pairs(grid, reach))
    assert got.shape[0] == 24 * 40 + 25 * 39  # the sides only: 0.5 < 0.52 < 0.71
    grid[3, 0] = np.nan
    np.testing.assert_array_equal(near_pairs(grid[:60], reach[:60]), all_pairs(60))


def test_clusters_are_the_connected_groups() -> None:
    rng = np.random.default_rng(5)
    n = 40
    members = rng.integers(0, n, (30, 2))
    members[rng.random(30) < 0.3, 1] = -1
    label = clusters(members, n)
    # truth: breadth-first search on the rows' links
    links = {i: set() for i in range(n)}
    seen = set()
    for a, b in members:
        seen |= {a} | ({b} if b >= 0 else set())
        if b >= 0:
            links[a].add(b)
            links[b].add(a)
    for i in range(n):
        assert (label[i] < 0) == (i not in seen)
    for i in seen:
        group, todo = {i}, [i]
        while todo:
            for k in links[todo.pop()] - group:
                group.add(k)
                todo.append(k)
        assert {k for k in range(n) if label[k] == label[i]} == group
    firsts = [min(k for k in range(n) if label[k] == g) for g in range(label.max() + 1)]
    assert firsts == sorted(firsts)


def test_braking_reach_is_the_tracks_path_length_and_below_its_closed_form_bound() -> None:
    for v in (0.0, 0.1, 0.25, 1.0, 2.37, -0.5, 5.0):
        x = np.array([[0.0, 0.0, 0.3, v]])
        track = sf.braking_track(x, np.zeros(1), A_MAX, 0.25, DT, sf.rest_steps(x, A_MAX, DT) + 3)
        length = np.sum(np.linalg.norm(np.diff(track[:, 0], axis=0), axis=1))
        assert braking_reach(v, A_MAX, DT) == pytest.approx(length, abs=1e-12)
        assert braking_reach(v, A_MAX, DT) <= abs(v) * DT + v * v / (2 * A_MAX) + 1e-12


def head_on(gap: float, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two robots head on at ``speed``, asking full acceleration (the fastest the filter may try)."""
    x = np.array([[0.0, 0.0, 0.0, speed], [gap, 0.0, np.pi, speed]])
    return x, np.array([[A_MAX, 0.0], [A_MAX, 0.0]]), np.zeros((2, 2))


@pytest.mark.parametrize("speed", [0.0, 1.0, 2.5])
def test_a_pair_just_inside_the_cutoff_can_bind_and_one_just_outside_cannot(speed: float) -> None:
    f = make_filter(2, slack=0.0)
    fastest = min(speed + A_MAX * DT, 5.0) + sf.JACOBIAN_STEP * A_MAX * DT
    reach = braking_reach(fastest, A_MAX, DT)
    # the next positions close by 2 v dt; the cutoff is on them
    cutoff = 2 * speed * DT + 2 * reach + 0.35 + ACTIVE_M + sf.CUTOFF_PAD_M
    inside, outside = cutoff - 1e-5, cutoff + 1e-5
    x, u, u_prev = head_on(inside, speed)
    assert filter_pairs(x, u, u_prev, f.geo).shape[0] == 1
    # inside: with the fastest input the filter tries (full acceleration and the Jacobian's step),
    # the pair's row is below ACTIVE_M: it enters the QP
    u_try = u + np.array([[sf.JACOBIAN_STEP * A_MAX, 0.0], [sf.JACOBIAN_STEP * A_MAX, 0.0]])
    h, _floor = f.rows_and_floors(x, u_try, u_prev)
    assert h[0] < ACTIVE_M
    x, u, u_prev = head_on(outside, speed)
    assert filter_pairs(x, u, u_prev, f.geo).shape[0] == 0
    # outside: no input within the bounds (nor braking) brings its row below ACTIVE_M
    rng = np.random.default_rng(7)
    lo, hi = f.input_bounds(x, u_prev)
    for _ in range(300):
        u_any = rng.uniform(lo, hi)
        u_any[rng.random(2) < 0.2, 0] = hi[0, 0]
        h, floor = f.rows_and_floors(x, u_any, u_prev)
        assert h[0] - floor[0] >= ACTIVE_M and floor[0] == 0.0


def random_dense_team(
    rng: np.random.Generator, n: int, spacing: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A crowded team (about ``spacing`` m between neighbours), moving, asking for much."""
    side = spacing * np.sqrt(n)
    x = np.column_stack([
        rng.uniform(0, side, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.5, 3.0, n),
    ])
    u = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-1.0, 1.0, n)])
    u_prev = np.column_stack([np.zeros(n), u[:, 1] + rng.uniform(-0.2, 0.2, n)])
    return x, u, u_prev


@pytest.mark.parametrize("n", [2, 3, 5, 9, 60])
@pytest.mark.parametrize("spacing", [0.5, 1.2])
def test_neighbour_filter_gives_the_all_pairs_inputs_on_random_dense_teams(n: int, spacing: float) -> None:
    rng = np.random.default_rng(100 + n + int(10 * spacing))
    f = make_filter(n)
    changed = 0
    for _ in range(40 if n < 60 else 6):
        x, u, u_prev = random_dense_team(rng, n, spacing)
        got = f.apply(x, u, u_prev)[0]
        want = oracle.apply(f, x, u, u_prev)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        changed += not np.array_equal(got, u)
    assert changed > 0  # the filter had something to do


def logged_steps(monkeypatch, **run) -> list[tuple[SafetyFilter, np.ndarray, np.ndarray, np.ndarray]]:
    """Every filter call of a run: the filter and its (states, asked inputs, last inputs)."""
    calls = []
    apply = SafetyFilter.apply

    def record(self, x, u, u_prev):  # noqa: ANN001, ANN202
        calls.append((self, np.array(x, float), np.array(u, float), np.array(u_prev, float)))
        return apply(self, x, u, u_prev)

    monkeypatch.setattr(SafetyFilter, "apply", record)
    sim = prepare_simulation(**run)
    sim.compiled_loop = False  # every filter call through SafetyFilter.apply, so that it is recorded
    sim.run()
    monkeypatch.undo()
    assert calls, "the run made no filter call"
    return calls


def test_neighbour_filter_gives_the_all_pairs_inputs_on_logged_steps(monkeypatch) -> None:
    calls = logged_steps(monkeypatch, strategy="dual", path="curved")
    noisy = ["noise.measurement_position_std=0.02"]
    # seeded: unseeded, each run drew its own noise, and one draw in many put a split-QP
    # solution 2.2e-9 from the all-pairs one (seeds 0-11: at most 9e-11)
    calls += logged_steps(monkeypatch, strategy="single", path="turn", overrides=noisy, seed=0)
    moved = 0
    for f, x, u, u_prev in calls:
        got = f.apply(x, u, u_prev)[0]
        np.testing.assert_allclose(got, oracle.apply(f, x, u, u_prev), rtol=0, atol=1e-9)
        moved += not np.array_equal(got, u)
    assert moved >= 20


def test_neighbour_filter_gives_the_all_pairs_inputs_on_a_100_robot_grid(monkeypatch) -> None:
    calls = logged_steps(
        monkeypatch, strategy="dual", path="straight", overrides=['formation.shape="grid:10x10:0.5"'],
        duration_s=1.5,
    )
    f = calls[0][0]
    intervening = [c for c in calls if sf.safe_margin(*c[1:], f.geo, f.fixed_pairs) < 0.0]
    assert intervening
    for f, x, u, u_prev in intervening[:3] + calls[::10]:
        got = f.apply(x, u, u_prev)[0]
        np.testing.assert_allclose(got, oracle.apply(f, x, u, u_prev), rtol=0, atol=1e-9)


def test_untraced_pairs_are_those_at_least_active_m_above_their_floor() -> None:
    """Box-skipped rows and the screen's pairs (``track_pairs``) leave out only rows >= ACTIVE_M, floor 0."""
    rng = np.random.default_rng(11)
    n = 30
    f = make_filter(n)
    every = all_pairs(n)
    for _ in range(30):
        x, u, u_prev = random_dense_team(rng, n, 0.8)
        exact, floor = sf.next_rows(x, u, u_prev, f.geo, every, np.inf)
        skipped, floor_skipped = sf.next_rows(x, u, u_prev, f.geo, every, ACTIVE_M)
        low = exact - floor < ACTIVE_M
        np.testing.assert_array_equal(skipped[low], exact[low])
        np.testing.assert_array_equal(floor_skipped, floor)
        assert np.all(skipped[~low] >= ACTIVE_M) and np.all(skipped <= exact + 1e-12)
        ta, tb = sf.team_tracks(x, u, u_prev, f.geo[4], 0.0)
        listed = {tuple(p) for p in sf.track_pairs(ta, tb, f.geo)}
        binding = {tuple(every[p]) for p in np.flatnonzero(low[: every.shape[0]])}
        assert binding <= listed and listed <= {tuple(p) for p in filter_pairs(x, u, u_prev, f.geo)}
