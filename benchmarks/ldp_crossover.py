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
from types import SimpleNamespace

import numpy as np


def logged_qps(horizon: int) -> list[tuple]:
    """The condensed QPs of dual curved at ``horizon``, in each controller's order: ``(H, f, A, upper,
    lower, n, m_g)``."""
    from formation_mpc.core.condense_kernels import condense_qp
    from formation_mpc.core.qp_kernel import drop_rows_that_cannot_bind
    from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.simulation import Simulation
    from formation_mpc.world.scenarios import build_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(build_scenario(resolve_settings("dual", None, [f"mpc.horizon={horizon}"]), "curved"))
    for c in sim.controllers:
        c.keep_problems = True
    sim.run()
    out = []
    for c in sim.controllers:
        for p in c.problems:
            terms = kernel_terms(p)
            ws = DenseWorkspace.for_sizes(p.horizon, terms[1].shape[1], terms[5].shape[1])
            n, m_g, _ = condense_qp(kernel_dynamics(p), terms, kernel_params(p), ws.buffers())
            m_g = drop_rows_that_cannot_bind((ws.A_g, ws.upper, ws.lower), n, m_g, horizon)
            out.append((ws.H[: n * n].copy(), ws.f[:n].copy(), ws.A_g[: max(1, m_g * n)].copy(),
                        ws.upper[: n + m_g].copy(), ws.lower[: n + m_g].copy(), n, m_g))
    return out


def time_both(qps: list[tuple], repeats: int) -> dict[str, float]:
    """Mean microseconds per QP each way (medians over ``repeats`` alternations), the largest difference."""
    import numba

    from formation_mpc.core.clock import clock_buffer, now_s
    from formation_mpc.core.jit import njit
    from formation_mpc.core.qp_kernel import solve_condensed
    from formation_mpc.qp.dense import DaqpBuffers

    size = max(q[5] for q in qps)
    rows = max(q[5] + q[6] for q in qps)
    shape = SimpleNamespace(f=np.zeros(size), upper=np.zeros(rows))
    ways = {
        "daqp": DaqpBuffers.for_workspace(shape, 1e-9, 1000, least_distance_from=size + 1),
        "ldp": DaqpBuffers.for_workspace(shape, 1e-9, 1000, least_distance_from=1),
    }
    data = tuple(numba.typed.List([q[i] for q in qps]) for i in range(5))
    sizes = np.array([[q[5], q[6]] for q in qps])

    @njit
    def replay(data: tuple, sizes: np.ndarray, solver: tuple, out: np.ndarray, clock: np.ndarray) -> float:
        sense, x, lam = solver[0], solver[1], solver[2]
        start = now_s(clock)
        for k in range(sizes.shape[0]):
            n, m_g = sizes[k, 0], sizes[k, 1]
            qp = (data[0][k], data[1][k], data[2][k], data[3][k], data[4][k], sense, x, lam)
            solve_condensed(qp, (n, m_g), solver)
            for i in range(n):
                out[k, i] = x[i]
        return now_s(clock) - start

    clock = clock_buffer()
    solutions = {way: np.zeros((len(qps), size)) for way in ways}
    times: dict[str, list[float]] = {way: [] for way in ways}
    for _ in range(repeats + 1):  # the first pass compiles and warms
        for way, buffers in ways.items():
            times[way].append(replay(data, sizes, buffers.as_tuple(), solutions[way], clock) / len(qps) * 1e6)
    return {
        "daqp_us": float(np.median(times["daqp"][1:])),
        "ldp_us": float(np.median(times["ldp"][1:])),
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
        qps = logged_qps(horizon)
        r = time_both(qps, args.repeats)
        ratio = r["daqp_us"] / r["ldp_us"]
        print(f"{horizon:>7} {r['median_variables']:>9.0f} {len(qps):>6} {r['daqp_us']:>13.2f}",
              f"{r['ldp_us']:>13.2f} {ratio:>6.2f} {r['max_difference']:>9.1e}", flush=True)


if __name__ == "__main__":
    main()
