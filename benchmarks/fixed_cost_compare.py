"""The fixed cost of a run in this tree against an older commit, and the same results, bit for bit.

The older tree (``--before``, a git ref) is exported as the package
``formation_mpc_before`` (see ``compare_before_after.py``), so both versions
run in this process, alternately:

* results: ``simulate()`` of the six paper scenarios and of a noisy, a
  faulted, a grid-team and a world-file run in both trees; every metric but
  the timings and every array of the log must be equal bit for bit (NaNs in
  the same places), or the script says which differ and exits with status 1;
* fixed cost: the CPU time of ``simulate()`` apart from ``Simulation.run``
  (``prepare_simulation`` and ``run_result``, as ``experiments/targets.py``
  times it), per paper scenario, the two trees alternating call by call,
  median over ``--repeats`` warm calls each;
* sweep throughput (``--sweep N``): the six paper runs through ``simulate()``,
  runs per CPU second, the two trees alternating grid by grid, median of N grids each.

Usage::

    PYTHONPATH=src python benchmarks/fixed_cost_compare.py --before 11f348e [--repeats 21] [--sweep 5]
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_before_after import export_before  # noqa: E402

PAPER = [(s, p) for s in ("single", "dual") for p in ("straight", "turn", "curved")]
TIMING = {"wall_time_s", "realtime_factor", "solve_time_median_us", "robot_step_time_median_us",
          "filter_time_median_us"}
WORLD = (
    "[arena]\nx_min = -2.0\nx_max = 22.0\ny_min = -1.2\ny_max = 1.2\n"
    "[[racks]]\nx_min = 6.0\nx_max = 14.0\ny_min = 0.62\ny_max = 1.2\n"
)


def cases(world_file: Path) -> list[tuple[str, dict]]:
    """The runs compared: the paper grid, noise, faults, a grid team, a world file."""
    out = [(f"{s} {p}", {"strategy": s, "path": p}) for s, p in PAPER]
    noise = [
        "noise.measurement_position_std=0.01", "noise.actuation_std=0.05", "noise.initial_heading_std=0.02"
    ]
    out += [
        ("dual curved, noisy", {"strategy": "dual", "path": "curved", "overrides": noise, "seed": 7}),
        ("hybrid turn, faulted", {"strategy": "hybrid", "path": "turn",
                                  "overrides": ["faults.slow_robot=2", "faults.slow_v_max=0.6"]}),
        ("dual straight, stopped robot", {"strategy": "dual", "path": "straight",
                                          "overrides": ["faults.stop_robot=3", "faults.stop_time_s=2.0"]}),
        ("dual straight, grid 3x2", {"strategy": "dual", "path": "straight",
                                     "overrides": ['formation.shape="grid:3x2:0.6"']}),
        ("dual straight, world file", {"strategy": "dual", "path": "straight", "world": world_file}),
        ("dual-full turn", {"strategy": "dual-full", "path": "turn", "seed": 3}),
    ]
    return [(label, {"seed": 1, **kwargs}) for label, kwargs in out]  # a drawn seed is in the metrics


def same(a: object, b: object) -> bool:
    """Equal bit for bit: arrays of the same shape, dtype and values (NaN where NaN), else ``==``."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, float) and isinstance(b, float):
        return a.hex() == b.hex()
    return type(a) is type(b) and a == b


def differences(new, old) -> list[str]:  # noqa: ANN001
    """What differs between two results: metric names and log fields."""
    out = []
    keys = set(new.metrics) | set(old.metrics)
    for k in sorted(keys - TIMING):
        if not same(new.metrics.get(k), old.metrics.get(k)):
            out.append(f"metrics[{k}]: {new.metrics.get(k)!r} vs {old.metrics.get(k)!r}")
    fields = set(vars(new.log)) | set(vars(old.log))
    for f in sorted(fields):
        if f.endswith("times_s") or f == "wall_time_s":
            continue
        a, b = getattr(new.log, f, None), getattr(old.log, f, None)
        if not same(a, b):
            out.append(f"log.{f}")
    return out


def fixed_cost_ms(api, strategy: str, path: str) -> float:  # noqa: ANN001
    """CPU ms of one ``prepare_simulation`` plus ``run_result`` around a ``Simulation.run``."""
    t0 = time.process_time()
    sim = api.prepare_simulation(strategy=strategy, path=path)
    t1 = time.process_time()
    log = sim.run()
    t2 = time.process_time()
    api.run_result(sim, log, strategy)
    return (t1 - t0 + time.process_time() - t2) * 1e3


def grid_runs_per_s(api) -> float:  # noqa: ANN001
    """Runs per CPU second of the paper grid through ``simulate()``."""
    t = time.process_time()
    for s, p in PAPER:
        api.simulate(strategy=s, path=p)
    return len(PAPER) / (time.process_time() - t)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="main", help="git ref of the older tree")
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--sweep", type=int, default=0, help="grids of the sweep throughput (0: none)")
    parser.add_argument("--no-timing", action="store_true", help="only compare the results")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, tmp)
        old_api = importlib.import_module(export_before(args.before, Path(tmp)) + ".api")
        new_api = importlib.import_module("formation_mpc.api")
        world = Path(tmp) / "aisle.toml"
        world.write_text(WORLD)
        failed = 0
        for label, kwargs in cases(world):
            diff = differences(new_api.simulate(**kwargs), old_api.simulate(**kwargs))
            print(f"{label:32s} {'same' if not diff else 'DIFFERENT: ' + ', '.join(diff)}")
            failed += bool(diff)
        if args.no_timing:
            return 1 if failed else 0
        print(f"\nfixed cost (CPU ms, median of {args.repeats} alternations)   {args.before:>10} {'now':>8}")
        before_all, now_all = [], []
        for s, p in PAPER:
            for api in (old_api, new_api):
                fixed_cost_ms(api, s, p)  # warm
            old, new = [], []
            for _ in range(args.repeats):
                old.append(fixed_cost_ms(old_api, s, p))
                new.append(fixed_cost_ms(new_api, s, p))
            before_all.append(float(np.median(old)))
            now_all.append(float(np.median(new)))
            print(f"{s + ' ' + p:48s} {before_all[-1]:10.2f} {now_all[-1]:8.2f}")
        label = "median over the paper scenarios"
        print(f"{label:48s} {np.median(before_all):10.2f} {np.median(now_all):8.2f}")
        if args.sweep:
            old, new = [], []
            for _ in range(args.sweep):
                old.append(grid_runs_per_s(old_api))
                new.append(grid_runs_per_s(new_api))
            label = f"sweep of the paper grid, runs/s (median of {args.sweep})"
            print(f"{label:48s} {np.median(old):10.1f} {np.median(new):8.1f}")
        return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
