"""All-pairs metrics walked in chunks of steps: the same values, bit for bit, as over the full array.

The reference of each test is the straightforward computation over the whole
(steps, pairs) array, written here with numpy; the chunked metrics must equal
it exactly (``==``, not approximately), with budgets small enough that the
log is cut into many chunks whose last one is partial.
"""

from __future__ import annotations

import tracemalloc
from itertools import combinations

import numpy as np
import pytest

from formation_mpc import simulate
from formation_mpc.sim.contacts import contact_summary, contact_text
from formation_mpc.sim.metrics import min_pair_distance, shape_error_stats, summarize
from formation_mpc.sim.pair_chunks import (
    CHUNK_BYTES,
    PAIR_STEP_BYTES,
    PAIR_TABLE_BYTES,
    chunk_bytes,
    chunk_steps,
    chunked_sum,
    step_chunks,
)
from formation_mpc.sim.run_budget import MAX_RUN_BYTES, run_bytes
from formation_mpc.world.formation import Formation, grid_formation


def full_pair_distances(positions: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Every pair's distance at every time as one (S, pairs) array, and the pairs."""
    pairs = list(combinations(range(positions.shape[1]), 2))
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    return np.linalg.norm(positions[:, i, :] - positions[:, j, :], axis=-1), pairs


def full_reference(positions: np.ndarray, formation, radii: np.ndarray, t: np.ndarray) -> dict[str, object]:
    """Shape error (start row skipped), minimum distance and contacts over the full arrays."""
    dist, pairs = full_pair_distances(positions)
    nominal = np.array([np.hypot(*(formation.offsets[a] - formation.offsets[b])) for a, b in pairs])
    shape = np.abs(dist[1:] - nominal) if positions.shape[0] > 1 else np.abs(dist - nominal)
    clear = dist - np.array([radii[a] + radii[b] for a, b in pairs])[None, :]
    touching = np.any(clear < 0.0, axis=1)
    first = None
    if np.any(touching):
        k = int(np.argmax(touching))
        first = (k, pairs[int(np.argmin(clear[k]))], float(-np.min(clear[k])))
    return {
        "shape_mean": float(np.mean(shape)),
        "shape_max": float(np.max(shape)),
        "min_distance": float(np.min(dist)),
        "min_clearance": float(np.min(clear)),
        "contact_steps": int(np.sum(touching)),
        "first": first,
    }


def check_against_reference(states: np.ndarray, formation, radii: np.ndarray, budget: int) -> None:
    t = 0.05 * np.arange(states.shape[0])
    positions = states[:, :, :2]
    ref = full_reference(positions, formation, radii, t)
    moving = positions[1:] if positions.shape[0] > 1 else positions
    assert shape_error_stats(moving, formation, budget) == (ref["shape_mean"], ref["shape_max"])
    assert min_pair_distance(positions, budget) == ref["min_distance"]
    got = contact_summary(states, radii, t, budget)
    assert got["min_clearance_m"] == ref["min_clearance"]
    assert got["contact_steps"] == ref["contact_steps"]
    if ref["first"] is None:
        assert got["first_contact"] is None and got["first_contact_step"] is None
    else:
        k, pair, overlap = ref["first"]
        assert got["first_contact_step"] == k
        assert got["first_contact"] == contact_text(pair, float(t[k]), overlap, states[k])


def test_chunked_sum_adds_in_numpys_order_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    for shape in [(1, 3), (5, 6), (97, 15), (300, 91), (40, 4950)]:
        values = rng.random(shape) * 10.0 ** rng.uniform(-6, 3, shape)  # wide range: order matters
        for rows in (1, 3, 17):
            for leaf in (128, 200, 5000, 10**7):
                blocks = (values[k : k + rows] for k in range(0, shape[0], rows))
                assert chunked_sum(blocks, values.size, leaf) == np.sum(values), (shape, rows, leaf)
    # adding chunk sums one after the other differs from numpy's order: the test above can fail
    values = np.random.default_rng(0).random(100_003)
    assert sum(float(np.sum(values[k : k + 1000])) for k in range(0, values.size, 1000)) != np.sum(values)
    assert chunked_sum((values[k : k + 1000] for k in range(0, values.size, 1000)), values.size, 1000) == (
        np.sum(values)
    )
    with pytest.raises(ValueError, match="count of numbers"):
        chunked_sum([values[:10]], 11, 128)


@pytest.mark.parametrize("steps,robots", [(1, 2), (2, 3), (7, 6), (50, 13)])
def test_random_logs_give_the_full_arrays_values(steps: int, robots: int) -> None:
    rng = np.random.default_rng(steps * 100 + robots)
    states = rng.uniform(-2.0, 2.0, (steps, robots, 4))
    formation = Formation(rng.uniform(-1.0, 1.0, (robots, 2)), side_pairs=())
    radii = rng.uniform(0.05, 0.4, robots)
    pairs = robots * (robots - 1) // 2
    # one step per chunk, a few steps per chunk (the last one partial), everything in one chunk
    for budget in (1, 3 * PAIR_STEP_BYTES * pairs, 10**9):
        check_against_reference(states, formation, radii, budget)


def test_the_final_state_counts_in_the_last_partial_chunk() -> None:
    rng = np.random.default_rng(5)
    formation = grid_formation(2, 3, 0.5)
    states = np.zeros((10, 6, 4))
    states[:, :, :2] = formation.offsets + rng.normal(0.0, 0.01, (10, 6, 2))
    states[-1, 4, :2] = states[-1, 5, :2] + [0.05, 0.0]  # robots 4 and 5 touch only at the end
    radii = np.full(6, 0.15)
    budget = 3 * PAIR_STEP_BYTES * 15  # chunks of 3, 3, 3 and 1 steps
    assert [s.stop - s.start for s in step_chunks(10, 15, budget)] == [3, 3, 3, 1]
    check_against_reference(states, formation, radii, budget)
    got = contact_summary(states, radii, 0.05 * np.arange(10), budget)
    assert got["contact_steps"] == 1 and got["first_contact_step"] == 9
    assert min_pair_distance(states[:, :, :2], budget) == pytest.approx(0.05, abs=1e-15)


def test_a_real_six_robot_run_gives_the_full_arrays_values() -> None:
    grid = ["formation.shape=grid:2x3:0.5"]
    result = simulate(strategy="single", path="turn", overrides=grid, duration_s=3.0)
    log, formation = result.log, result.scenario.formation
    radii = result.log.radii if getattr(result.log, "radii", None) is not None else np.full(6, 0.15)
    ref = full_reference(log.states[:, :, :2], formation, radii, log.t)
    m = result.metrics
    assert (m["shape_error_mean_m"], m["shape_error_max_m"]) == (ref["shape_mean"], ref["shape_max"])
    assert m["min_pair_distance_m"] == ref["min_distance"]
    assert m["min_clearance_m"] == ref["min_clearance"]
    assert m["contact_steps"] == ref["contact_steps"]
    for budget in (1, 7 * PAIR_STEP_BYTES * 15):  # 1 and 7 steps per chunk
        check_against_reference(log.states, formation, radii, budget)
    geometric = summarize(log.states[:, :, :2], formation, result.scenario.centerline)
    assert geometric["shape_error_mean_m"] == ref["shape_mean"]


def test_peak_memory_is_one_chunk_not_the_whole_log() -> None:
    rng = np.random.default_rng(2)
    steps, robots = 400, 60
    pairs = robots * (robots - 1) // 2
    positions = rng.uniform(-5.0, 5.0, (steps, robots, 2))
    formation = Formation(rng.uniform(-3.0, 3.0, (robots, 2)), side_pairs=())
    full_array = 8 * steps * pairs  # 5.7 MB, one of the several arrays a full computation holds
    budget = 2**20
    tracemalloc.start()
    try:
        shape_error_stats(positions, formation, budget)
        min_pair_distance(positions, budget)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert chunk_steps(pairs, budget) * PAIR_STEP_BYTES * pairs <= budget
    assert peak <= chunk_bytes(steps, pairs, budget) < full_array, (peak, chunk_bytes(steps, pairs, budget))


def test_the_budget_counts_the_log_and_one_chunk() -> None:
    # 1000 robots over the default 60 s (1200 steps at 0.05 s): the log and one chunk, under 1 GB
    need = run_bytes(1200, 1000, 5)
    assert need < 1e9 < MAX_RUN_BYTES
    log = 8 * 1200 * 1000 * (4 * 6 + 16)
    assert need - log == pytest.approx(3 * 1000 * 1201 * PAIR_STEP_BYTES + chunk_bytes(1201, 499_500))
    assert chunk_bytes(1201, 499_500) <= CHUNK_BYTES + PAIR_TABLE_BYTES * 499_500


def test_distances_are_numpys_norm_bit_for_bit_even_at_extremes() -> None:
    from formation_mpc.sim.pair_chunks import all_pair_index, distances

    rng = np.random.default_rng(8)
    positions = rng.normal(0.0, 1.0, (4, 7, 2)) * 10.0 ** rng.uniform(-160, 160, (4, 7, 2))
    positions[0, 0] = [np.inf, 0.0]
    positions[1, 2] = [np.nan, 1.0]
    first, second = all_pair_index(7)
    with np.errstate(all="ignore"):  # squares overflow to inf on both sides
        want = np.linalg.norm(positions[:, first, :] - positions[:, second, :], axis=-1)
        got = distances(positions, first, second)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(want))


def test_the_pair_index_is_read_only_and_that_of_triu_indices() -> None:
    from formation_mpc.sim.pair_chunks import all_pair_index

    for n in (1, 2, 4, 7, 30):
        first, second = all_pair_index(n)
        expected = np.triu_indices(n, 1)
        assert np.array_equal(first, expected[0]) and np.array_equal(second, expected[1])
        assert not first.flags.writeable and not second.flags.writeable
        with pytest.raises(ValueError):
            first[...] = 0
    assert all_pair_index(4)[0] is all_pair_index(4)[0]
