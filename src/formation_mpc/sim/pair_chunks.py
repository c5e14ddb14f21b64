"""All-pairs reductions over a recorded run in bounded memory.

A metric over every pair of robots at every recorded state looks at
``S n (n - 1) / 2`` numbers: 1200 steps of 1000 robots are 6e8 of them, 4.8 GB
for one array and several times that for the arrays that make it. The
functions here walk the log in chunks of consecutive states, as many as keep
one chunk's arrays within a memory budget (:data:`CHUNK_BYTES`), so the extra
memory of a metric is that of one chunk, ``O(n^2)``, whatever the run's length.

The values are the same, bit for bit, as the same reduction over the full
array: a minimum, a maximum, a count or a first index does not depend on the
order in which the chunks are seen, and :func:`chunked_sum` adds in the order
numpy's pairwise summation uses for one contiguous array (``np.sum`` of a
C-ordered float64 array of any shape).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Iterator

import numpy as np

CHUNK_BYTES = 256 * 2**20
"""Memory budget of one chunk of an all-pairs metric (bytes, 256 MiB)."""

PAIR_STEP_BYTES = 64
"""Peak bytes one pair at one recorded state takes within a chunk, an upper bound: the gathered
coordinates, their differences and the distance (24 to 32 bytes, measured with ``tracemalloc``), the
metric's own array (8) and the summation buffers of :func:`chunked_sum` (up to 24)."""

PAIR_TABLE_BYTES = 128
"""Bytes per pair of the tables kept for the whole run, an upper bound: the pair indices, nominal
distances and contact distances of the metrics and of the team monitor, and the monitor's tuple of
pairs."""

PAIRWISE_BLOCK = 128
"""Largest run of numbers numpy's pairwise summation adds without splitting (``PW_BLOCKSIZE``)."""


@functools.lru_cache(maxsize=4)
def all_pair_index(n: int) -> tuple[np.ndarray, np.ndarray]:
    """First and second robot of every pair of ``n`` robots, in ``itertools.combinations`` order.

    Read-only arrays, built once per team size (a cache of a pure function:
    every metric over all pairs of a run asks for them).
    """
    first, second = np.triu_indices(n, 1)
    first.setflags(write=False)
    second.setflags(write=False)
    return first, second


def distances(positions: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Distance of each pair ``(first[p], second[p])`` at each time: positions (S, n, 2) -> (S, pairs), m.

    ``sqrt(dx * dx + dy * dy)``, the same operations, hence the same bits, as
    ``np.linalg.norm`` of the difference along its last axis, on one
    coordinate at a time (a third of the memory, several times faster).
    """
    x = np.ascontiguousarray(positions[..., 0])
    y = np.ascontiguousarray(positions[..., 1])
    dx = x[:, first] - x[:, second]
    dy = y[:, first] - y[:, second]
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx)


def chunk_steps(pairs: int, budget_bytes: int = CHUNK_BYTES) -> int:
    """How many recorded states one chunk of an all-pairs metric over ``pairs`` pairs holds (at least one).

    With :data:`PAIR_STEP_BYTES` per pair and state, one state of the largest
    team (2000 robots, 2e6 pairs) takes 128 MB, within the default budget.
    """
    return max(1, int(budget_bytes // (PAIR_STEP_BYTES * max(1, pairs))))


def chunk_bytes(steps: int, pairs: int, budget_bytes: int = CHUNK_BYTES) -> int:
    """Peak extra memory of an all-pairs metric over ``steps`` states and ``pairs`` pairs (bytes)."""
    return PAIR_STEP_BYTES * pairs * min(steps, chunk_steps(pairs, budget_bytes)) + PAIR_TABLE_BYTES * pairs


def step_chunks(steps: int, pairs: int, budget_bytes: int = CHUNK_BYTES) -> Iterator[slice]:
    """Consecutive slices of ``range(steps)``, each of at most :func:`chunk_steps` states."""
    size = chunk_steps(pairs, budget_bytes)
    for start in range(0, steps, size):
        yield slice(start, min(steps, start + size))


def _split(n: int) -> int:
    """Length of the first half where numpy's pairwise summation splits ``n`` numbers."""
    half = n // 2
    return half - half % 8


def _leaf_sizes(n: int, leaf: int) -> list[int]:
    """Lengths, in order, of the nodes of numpy's pairwise summation tree that hold at most ``leaf``."""
    if n <= leaf:
        return [n]
    half = _split(n)
    return _leaf_sizes(half, leaf) + _leaf_sizes(n - half, leaf)


def _combine(n: int, leaf: int, sums: Iterator[float]) -> float:
    """Add the leaves' sums up the tree of :func:`_leaf_sizes` (the same additions numpy makes)."""
    if n <= leaf:
        return next(sums)
    half = _split(n)
    left = _combine(half, leaf, sums)
    return left + _combine(n - half, leaf, sums)


def chunked_sum(blocks: Iterable[np.ndarray], total: int, leaf: int) -> float:
    """``np.sum`` of the blocks' numbers one after the other, bit for bit, holding about ``leaf`` at a time.

    Parameters
    ----------
    blocks : iterable of ndarray (float64)
        Consecutive parts of one array in C order (rows of it, say), seen once
        each.
    total : int
        How many numbers the blocks hold together.
    leaf : int
        Largest run of numbers summed in one piece (raised to
        :data:`PAIRWISE_BLOCK`); memory holds at most ``leaf`` plus two blocks.

    Returns
    -------
    float
        The sum, added in the order of numpy's pairwise summation of the
        whole array: the tree's nodes of at most ``leaf`` numbers are summed
        by numpy itself, and their sums added up the same tree.

    Raises
    ------
    ValueError
        When the blocks do not hold ``total`` numbers.
    """
    leaf = max(PAIRWISE_BLOCK, int(leaf))
    sizes = _leaf_sizes(int(total), leaf) if total > 0 else []
    sums: list[float] = []
    pending: list[np.ndarray] = []
    have = 0
    for block in blocks:
        pending.append(np.ravel(block))
        have += pending[-1].size
        while len(sums) < len(sizes) and have >= sizes[len(sums)]:
            size = sizes[len(sums)]
            buffer = pending[0] if len(pending) == 1 else np.concatenate(pending)
            sums.append(np.add.reduce(buffer[:size]))
            pending = [buffer[size:].copy()] if buffer.size > size else []
            have -= size
    if have or len(sums) != len(sizes):
        raise ValueError(f"chunked_sum: the blocks hold a different count of numbers than {total}")
    return float(_combine(int(total), leaf, iter(sums))) if sizes else 0.0
