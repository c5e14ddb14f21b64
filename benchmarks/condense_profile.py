"""``condense_qp`` of this tree against an older commit's, side by side in one process.

The older ``core/condense_kernels.py`` (``--before``, a git ref) is loaded
from git as a module of its own; both kernels condense the QPs a readable run
of dual curved solves at each horizon (``--random``: random problems of
``tests/problem_factory.py`` instead), timed alternately in compiled loops
(CPU time, median over rounds of each problem's time, then the median over
the problems), and their outputs (``H``, ``f``, ``A_g``, the bounds, ``n``,
``m_g``, the constant) are compared bit for bit.

    PYTHONPATH=src python benchmarks/condense_profile.py --before 096019b [--horizons 5 10 20]
        [--problems /tmp/problems.pickle]
"""

from __future__ import annotations

import argparse
import importlib.util
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from formation_mpc.core import condense_kernels as new_module
from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario

ROOT = Path(__file__).resolve().parents[1]
KERNEL = "src/formation_mpc/core/condense_kernels.py"


def load_before(ref: str, folder: Path):  # noqa: ANN201 - a module
    """``condense_kernels`` as it was at ``ref``, imported as ``condense_kernels_before``."""
    source = subprocess.run(["git", "show", f"{ref}:{KERNEL}"], cwd=ROOT, check=True, capture_output=True,
                            text=True).stdout
    path = folder / "condense_kernels_before.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("condense_kernels_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def repeater(kernel):  # noqa: ANN001, ANN201 - a numba dispatcher
    """A compiled loop calling ``kernel`` ``reps`` times (not cached: it inlines the kernel)."""

    @numba.njit
    def repeat(reps: int, dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple) -> None:
        for _ in range(reps):
            kernel(dyn, terms, params, ws)

    return repeat


def logged_problems(horizon: int, samples: int) -> list:
    """About ``samples`` QPs a readable dual curved run at ``horizon`` solves."""
    settings = resolve_settings("dual", None, [f"mpc.horizon={horizon}"])
    sim = Simulation(build_scenario(settings, "curved"))
    for c in sim.controllers:
        c.keep_problems = True
    sim.run()
    problems = [p for c in sim.controllers for p in c.problems]
    return problems[:: max(1, len(problems) // samples)]


def random_problems(horizon: int, samples: int) -> list:
    """``samples`` problems of ``tests/problem_factory.random_problem``."""
    sys.path.insert(0, str(ROOT / "tests"))
    from problem_factory import random_problem

    rng = np.random.default_rng(0)
    return [random_problem(rng, horizon) for _ in range(samples)]


def outputs(kernel, problem) -> tuple:  # noqa: ANN001
    """What ``kernel`` writes for ``problem`` into fresh buffers (NaN-filled first: unwritten shows)."""
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(problem.horizon, terms[1].shape[1], terms[5].shape[1])
    for buffer in (ws.H, ws.f, ws.A_g, ws.upper, ws.lower):
        buffer[:] = np.nan
    n, m_g, constant = kernel(kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers())
    qp = ws.qp(n, m_g, constant, n - m_g)
    return (n, m_g, constant, qp.H.copy(), qp.f.copy(), qp.A_g.copy(), ws.upper[: n + m_g].copy(),
            ws.lower[: n + m_g].copy())


def same(a: tuple, b: tuple) -> bool:
    """Bit for bit (as values: ``-0.0 == 0.0``)."""
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def time_pair(kernels: list, problem, reps: int, rounds: int) -> list[float]:  # noqa: ANN001
    """Median CPU seconds per call of each kernel on ``problem``, timed alternately."""
    terms = kernel_terms(problem)
    ws = DenseWorkspace.for_sizes(problem.horizon, terms[1].shape[1], terms[5].shape[1])
    args = (kernel_dynamics(problem), terms, kernel_params(problem), ws.buffers())
    times: list[list[float]] = [[] for _ in kernels]
    for kernel in kernels:
        kernel(1, *args)
    for _ in range(rounds):
        for i, kernel in enumerate(kernels):
            t = time.process_time()
            kernel(reps, *args)
            times[i].append((time.process_time() - t) / reps)
    return [float(np.median(t)) for t in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="096019b")
    parser.add_argument("--horizons", type=int, nargs="*", default=[5, 10, 20])
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--random", action="store_true")
    parser.add_argument("--problems", type=Path, default=None,
                        help="a pickle of the problems: written when missing, read when present")
    ns = parser.parse_args()
    saved = pickle.loads(ns.problems.read_bytes()) if ns.problems and ns.problems.is_file() else {}
    with tempfile.TemporaryDirectory() as folder:
        before = load_before(ns.before, Path(folder))
        kernels = [repeater(before.condense_qp), repeater(new_module.condense_qp)]
        print(f"condense_qp, microseconds per QP (CPU, medians): {ns.before} vs this tree")
        print(f"{'T':>3} {'before':>8} {'after':>8} {'ratio':>6}  outputs")
        for T in ns.horizons:
            if T not in saved:
                saved[T] = random_problems(T, ns.samples) if ns.random else logged_problems(T, ns.samples)
                if ns.problems:
                    ns.problems.write_bytes(pickle.dumps(saved))
            problems = saved[T]
            equal = sum(same(outputs(before.condense_qp, p), outputs(new_module.condense_qp, p))
                        for p in problems)
            reps = max(20, 4000 // T)
            pairs = np.array([time_pair(kernels, p, reps, ns.rounds) for p in problems]) * 1e6
            old, new = np.median(pairs[:, 0]), np.median(pairs[:, 1])
            print(f"{T:>3} {old:8.3f} {new:8.3f} {new / old:6.2f}  {equal}/{len(problems)} bit-identical")


if __name__ == "__main__":
    main()
