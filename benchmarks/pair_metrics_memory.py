"""Time and peak memory of the all-pairs metrics on a synthetic log of a large team.

Usage: ``PYTHONPATH=src python benchmarks/pair_metrics_memory.py [ROWS COLS STATES]``
(default 10 x 100 robots, 1201 recorded states: the default 60 s at 0.05 s).
Peak memory is what ``tracemalloc`` sees numpy allocate beyond the log itself.
"""

from __future__ import annotations

import sys
import time
import tracemalloc

import numpy as np

from formation_mpc.sim.contacts import contact_summary
from formation_mpc.sim.metrics import min_pair_distance, shape_error_stats
from formation_mpc.sim.pair_chunks import chunk_bytes
from formation_mpc.world.formation import grid_formation


def main() -> None:
    rows, cols, states_n = (int(a) for a in sys.argv[1:4]) if len(sys.argv) > 3 else (10, 100, 1201)
    formation = grid_formation(rows, cols, 0.5)
    n = formation.size
    rng = np.random.default_rng(0)
    states = np.zeros((states_n, n, 4))
    states[:, :, :2] = formation.offsets + rng.normal(0.0, 0.01, (states_n, n, 2))
    states[:, :, 0] += 0.05 * np.arange(states_n)[:, None]
    t = 0.05 * np.arange(states_n)
    pairs = n * (n - 1) // 2
    budget = chunk_bytes(states_n, pairs) / 1e6
    print(f"{n} robots, {states_n} states, {pairs} pairs; one full (states, pairs) array: "
          f"{8 * states_n * pairs / 1e9:.2f} GB; budgeted chunk and tables: {budget:.0f} MB")
    for name, call in (
        ("shape error mean/max", lambda: shape_error_stats(states[1:, :, :2], formation)),
        ("min pair distance", lambda: min_pair_distance(states[:, :, :2])),
        ("clearance/contacts", lambda: contact_summary(states, np.full(n, 0.15), t)),
    ):
        tracemalloc.start()
        start = time.perf_counter()
        call()
        wall = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"{name:22s} {wall:7.1f} s  peak {peak / 1e6:7.0f} MB")


if __name__ == "__main__":
    main()
