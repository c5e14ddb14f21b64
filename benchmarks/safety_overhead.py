"""What the safety layer adds to a robot's control step, side by side in one process (medians).

For each scenario the run is simulated once; its log holds the wall time of
every robot's MPC step and of every safety-filter call (the whole team's:
estimate, barrier check, and the QP when it intervenes). The team monitor
(contacts, squeeze, stretch, prediction gap) is timed by replaying the run's
states through it. A robot's share of the layer is the team's time divided by
the number of robots.

    PYTHONPATH=src python benchmarks/safety_overhead.py [--json benchmarks/results/safety_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from formation_mpc.api import simulate
from formation_mpc.sim.monitor import TeamMonitor

SCENARIOS = [
    ("single", "straight"),
    ("single", "turn"),
    ("single", "curved"),
    ("dual", "straight"),
    ("dual", "turn"),
    ("dual", "curved"),
    ("dual", "composite"),
    ("hybrid", "composite"),
]


def monitor_times_s(result) -> np.ndarray:
    """Wall time (s) of the monitor's per-step work, replayed over the run's states."""
    sc, log = result.scenario, result.log
    monitor = TeamMonitor(sc.formation, log.radii, sc.settings.faults, sc.settings.mpc.dt)
    times = np.empty(log.steps)
    for k in range(log.steps):
        start = time.perf_counter()
        monitor.observe(log.states[k])
        monitor.expect(log.states[k], log.inputs[k])
        monitor.check(log.states[k + 1], float(log.t[k + 1]))
        times[k] = time.perf_counter() - start
    return times


def measure(strategy: str, path: str) -> dict[str, float]:
    """Medians (us) of one run: robot step, the layer's share per robot, and their ratio."""
    result = simulate(strategy=strategy, path=path)
    log = result.log
    n = log.states.shape[1]
    robot_us = float(np.median(log.step_times_s) * 1e6)
    filter_us = float(np.median(log.filter_times_s) * 1e6) / n
    monitor_us = float(np.median(monitor_times_s(result)) * 1e6) / n
    return {
        "strategy": strategy,
        "path": path,
        "robot_step_median_us": robot_us,
        "filter_per_robot_median_us": filter_us,
        "monitor_per_robot_median_us": monitor_us,
        "overhead_ratio": (filter_us + monitor_us) / robot_us,
        "filter_interventions": int(result.metrics["filter_interventions"]),
        "filter_intervening_median_us": float(
            np.median(
                log.filter_times_s[np.any(np.abs(log.inputs - log.nominal_inputs) > 1e-12, axis=(1, 2))]
            )
            * 1e6
        )
        if result.metrics["filter_interventions"]
        else 0.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    simulate(strategy="single", path="straight", duration_s=0.5)  # compile the kernels first
    rows = [measure(s, p) for s, p in SCENARIOS]
    print(
        "| strategy | path | robot step (us) | filter per robot (us) | monitor per robot (us) | overhead "
        "| interventions | intervening filter call (us, team) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['strategy']} | {r['path']} | {r['robot_step_median_us']:.1f} "
            f"| {r['filter_per_robot_median_us']:.1f} | {r['monitor_per_robot_median_us']:.1f} "
            f"| {100 * r['overhead_ratio']:.0f}% | {r['filter_interventions']} "
            f"| {r['filter_intervening_median_us']:.0f} |"
        )
    worst = max(r["overhead_ratio"] for r in rows)
    print(f"\nlargest overhead: {100 * worst:.0f}% of a robot's control step (median)")
    if args.json is not None:
        args.json.write_text(
            json.dumps({"scenarios": rows, "largest_overhead_ratio": worst}, indent=2) + "\n"
        )


if __name__ == "__main__":
    main()
