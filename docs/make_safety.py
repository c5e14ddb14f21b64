"""Measure what the safety layer prevents: the tables of docs/safety.md.

Runs, for every strategy on the paper's paths and the composite route, seeded
noisy batches (measurement noise 3 cm and 0.03 rad, actuation noise 0.06,
horizon 5 and 10) with the safety filter on and off, and a stopped robot
(front and rear, early and late) on every path; prints Markdown tables of the
runs with a contact, the smallest clearance and the outcomes.

    PYTHONPATH=src python docs/make_safety.py [--seeds N] [--quick]
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from formation_mpc.api import simulate

STRATEGIES = ("single", "dual", "dual-full", "hybrid")
PATHS = ("straight", "turn", "curved", "composite")
NOISE = [
    "noise.measurement_position_std=0.03",
    "noise.measurement_heading_std=0.03",
    "noise.actuation_std=0.06",
]


def batch(strategy: str, path: str, overrides: list[str], seeds: range) -> tuple[int, float, Counter]:
    """Runs with a contact, the smallest clearance (m) and the outcomes of one seeded batch."""
    touched, worst, outcomes = 0, np.inf, Counter()
    for seed in seeds:
        m = simulate(strategy=strategy, path=path, overrides=overrides, seed=seed).metrics
        touched += m["contact_steps"] > 0
        worst = min(worst, m["min_clearance_m"])
        outcomes[m["outcome"]] += 1
    return touched, worst, outcomes


VARIANTS = {
    "on": ["safety.filter=true"],
    "filter off": ["safety.filter=false"],
    "both off": ["safety.filter=false", "safety.avoidance=false"],
}
"""Filter and MPC separation constraints both on; the filter off; both off (the controllers of before)."""


def noise_table(seeds: range, paths: tuple[str, ...]) -> None:
    print("| strategy | path | horizon | safety | runs with contact | min clearance (m) | outcomes |")
    print("|---|---|---|---|---|---|---|")
    for strategy in STRATEGIES:
        for path in paths:
            for horizon in (5, 10):
                for name, variant in VARIANTS.items():
                    over = [*NOISE, f"mpc.horizon={horizon}", *variant]
                    touched, worst, outcomes = batch(strategy, path, over, seeds)
                    text = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
                    print(
                        f"| {strategy} | {path} | {horizon} | {name} "
                        f"| {touched}/{len(seeds)} | {worst:.3f} | {text} |",
                        flush=True,
                    )


def stop_table(paths: tuple[str, ...], times: tuple[float, ...]) -> None:
    print(
        "| strategy | path | stopped robot | at (s) | outcome | min clearance (m) | max final speed (m/s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for strategy in STRATEGIES:
        for path in paths:
            for robot in (0, 1, 2, 3):
                for t in times:
                    r = simulate(
                        strategy=strategy,
                        path=path,
                        overrides=[f"faults.stop_robot={robot}", f"faults.stop_time_s={t}"],
                    )
                    m = r.metrics
                    print(
                        f"| {strategy} | {path} | {robot} | {t:g} | {m['outcome']} "
                        f"| {m['min_clearance_m']:.3f} "
                        f"| {np.max(np.abs(r.log.states[-1, :, 3])):.4f} |",
                        flush=True,
                    )


def margin_table(seeds: range) -> None:
    """Runs with a contact against measurement noise and the filter's allowance (``safety.noise_sigmas``)."""
    print(
        "| position noise (m) | heading noise (rad) | noise_sigmas | runs with contact | min clearance (m) "
        "| goal |"
    )
    print("|---|---|---|---|---|---|")
    for sigma in (0.02, 0.03):
        for k in (0.0, 1.0, 2.0, 3.0):
            over = [
                f"noise.measurement_position_std={sigma}",
                f"noise.measurement_heading_std={sigma}",
                "noise.actuation_std=0.06",
                f"safety.noise_sigmas={k}",
            ]
            touched, worst, goals, runs = 0, np.inf, 0, 0
            for strategy in ("single", "dual"):
                for path in ("turn", "curved"):
                    t, w, outcomes = batch(strategy, path, over, seeds)
                    touched, worst, goals, runs = (
                        touched + t,
                        min(worst, w),
                        goals + outcomes["goal"],
                        runs + len(seeds),
                    )
            print(
                f"| {sigma:g} | {sigma:g} | {k:g} | {touched}/{runs} | {worst:.3f} | {goals}/{runs} |",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--quick", action="store_true", help="paper paths only, 3 seeds, two stop times")
    parser.add_argument("--only", choices=("noise", "stop", "margin"), default=None)
    args = parser.parse_args()
    seeds = range(3) if args.quick else range(args.seeds)
    paths = ("straight", "turn", "curved") if args.quick else PATHS
    if args.only in (None, "noise"):
        noise_table(seeds, paths)
    if args.only in (None, "stop"):
        stop_table(paths, (2.0, 6.0) if args.quick else (1.0, 4.0, 7.0))
    if args.only in (None, "margin"):
        margin_table(seeds)


if __name__ == "__main__":
    main()
