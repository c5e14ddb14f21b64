"""DAQP's own setup against the least-distance form built in compiled code, per QP, by horizon.

Every QP a run of dual curved solves at each horizon (robot by robot, the
problems kept, condensed and with the rows that cannot bind dropped as the core
does) is replayed in one compiled loop through
``core.qp_kernel.solve_condensed`` with the buffers' ``least_distance_from`` set
so that every QP goes one way: DAQP's own setup and solve (``solve_reusing``),
or the least-distance form and DAQP on it (warm-started from the QP before,
which is the same robot's previous QP but at a robot's first). The two ways
alternate ``--repeats`` times; the figures are medians of the mean time per QP
(``time.perf_counter`` read in the compiled loop), with the largest difference
between the two ways' solutions. ``core/ldp_kernel.MIN_VARIABLES`` is chosen
from this table.

Usage::

    PYTHONPATH=src python benchmarks/ldp_crossover.py [--horizons 5 8 10 12 15 20 30] [--repeats 5]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np


def time_both(horizon: int, repeats: int) -> dict[str, float]:
    """Mean microseconds per QP each way (medians over ``repeats`` alternations), the largest difference."""
    from formation_mpc.experiments.targets import _logged_qps, condensed_qps, replay_seconds, solver_buffers

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problems, _log = _logged_qps(horizon)
    qps = condensed_qps(problems)
    sizes = qps[1]
    ways = {"daqp": solver_buffers(sizes, int(sizes[:, 0].max()) + 1), "ldp": solver_buffers(sizes, 1)}
    times: dict[str, list[float]] = {way: [] for way in ways}
    solutions = {}
    for _ in range(repeats):
        for way, buffers in ways.items():
            seconds, solutions[way] = replay_seconds(qps, buffers, 1)
            times[way].append(seconds[0] / len(problems) * 1e6)
    return {
        "qps": len(problems),
        "daqp_us": float(np.median(times["daqp"])),
        "ldp_us": float(np.median(times["ldp"])),
        "max_difference": float(np.abs(solutions["daqp"] - solutions["ldp"]).max()),
        "median_variables": float(np.median(sizes[:, 0])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=[5, 8, 10, 12, 15, 20, 30])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    head = ("horizon", 7), ("variables", 9), ("QPs", 6), ("DAQP own (us)", 13), ("LDP form (us)", 13)
    print(" ".join(f"{name:>{width}}" for name, width in head), f"{'ratio':>6} {'max |dx|':>9}")
    for horizon in args.horizons:
        r = time_both(horizon, args.repeats)
        ratio = r["daqp_us"] / r["ldp_us"]
        print(f"{horizon:>7} {r['median_variables']:>9.0f} {r['qps']:>6} {r['daqp_us']:>13.2f}",
              f"{r['ldp_us']:>13.2f} {ratio:>6.2f} {r['max_difference']:>9.1e}", flush=True)


if __name__ == "__main__":
    main()
