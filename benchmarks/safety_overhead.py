"""What the safety layer adds to a robot's control step, side by side in one process (medians).

For each scenario the run is simulated once; its log holds the wall time of
every robot's MPC step and of every safety-filter call (the whole team's:
estimate, barrier check, and the QP when it intervenes). The team monitor
(contacts, squeeze, stretch, prediction gap) is timed by replaying the run's
states through it. A robot's share of the layer is the team's time divided by
the number of robots.

The filter's own cost per step (``--cost``): every call of a run is logged and
replayed through :meth:`SafetyFilter.apply` in CPU time (medians of
repeats): the mean per step, the screening steps (inputs pass unchanged) and
the steps that need the QP, on dual curved, a 10x10 grid and a 25x40 grid on
the straight aisle; and the real-time factor of the 1000-robot run
(``Simulation.run``, CPU) with the filter on and off.

    PYTHONPATH=src python benchmarks/safety_overhead.py [--json benchmarks/results/safety_overhead.json]
    PYTHONPATH=src python benchmarks/safety_overhead.py --cost
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from formation_mpc.api import simulate
from formation_mpc.sim.monitor import TeamMonitor
from formation_mpc.sim.safety_filter import SafetyFilter

COST_RUNS = [  # name, strategy, path, overrides, duration (s)
    ("dual curved", "dual", "curved", [], None),
    ("grid 10x10", "dual", "straight", ['formation.shape="grid:10x10:0.5"'], 3.0),
    ("grid 25x40", "dual", "straight", ['formation.shape="grid:25x40:0.5"'], 0.5),
]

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


def logged_calls(strategy: str, path: str, overrides: list[str], duration_s: float | None) -> list[tuple]:
    """Every filter call of one run: ``(filter, states, asked inputs, last inputs)``."""
    calls = []
    apply = SafetyFilter.apply

    def record(self, x, u, u_prev):  # noqa: ANN001, ANN202
        calls.append((self, np.array(x, float), np.array(u, float), np.array(u_prev, float)))
        return apply(self, x, u, u_prev)

    SafetyFilter.apply = record
    try:
        simulate(strategy=strategy, path=path, overrides=overrides, duration_s=duration_s)
    finally:
        SafetyFilter.apply = apply
    return calls


def filter_cost(
    strategy: str, path: str, overrides: list[str], duration_s: float | None, repeats: int = 5
) -> dict:
    """CPU time (us) of the filter per step on a run's logged calls: mean, screening and QP steps."""
    calls = logged_calls(strategy, path, overrides, duration_s)
    times = np.empty((repeats, len(calls)))
    moved = np.zeros(len(calls), dtype=bool)
    for r in range(repeats):
        for k, (f, x, u, u_prev) in enumerate(calls):
            start = time.process_time()
            out = f.apply(x, u, u_prev)[0]
            times[r, k] = time.process_time() - start
            moved[k] = not np.array_equal(out, u)
    per_step = np.median(times, axis=0) * 1e6
    screen = per_step[~moved]
    return {
        "robots": int(calls[0][1].shape[0]),
        "steps": len(calls),
        "intervening_steps": int(moved.sum()),
        "mean_us": float(np.mean(per_step)),
        "screen_median_us": float(np.median(screen)) if screen.size else 0.0,
        "intervening_median_us": float(np.median(per_step[moved])) if moved.any() else 0.0,
    }


def cost_table() -> dict:
    """The filter's cost per step on the ``COST_RUNS`` and the 1000-robot real-time factor, printed."""
    from formation_mpc.experiments.targets import realtime_factor

    rows = {name: filter_cost(*run) for name, *run in COST_RUNS}
    print(
        "| run | robots | steps | intervening steps | mean (us) | screening step (us) "
        "| intervening step (us) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['robots']} | {r['steps']} | {r['intervening_steps']} | {r['mean_us']:.1f} "
            f"| {r['screen_median_us']:.1f} | {r['intervening_median_us']:.1f} |"
        )
    big = ['formation.shape="grid:25x40:0.5"']
    rtf = {
        on: realtime_factor("dual", "straight", [*big, f"safety.filter={on}"], 3, False, 0.5)["rtf_cpu"]
        for on in ("true", "false")
    }
    print(f"\n1000 robots, straight, Simulation.run: {rtf['true']:.2f}x real time with the filter, "
          f"{rtf['false']:.2f}x without (CPU)")
    return {"filter_cost": rows, "rtf_1000_filter": rtf["true"], "rtf_1000_no_filter": rtf["false"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--cost", action="store_true", help="the filter's cost per step only")
    args = parser.parse_args()
    simulate(strategy="single", path="straight", duration_s=0.5)  # compile the kernels first
    if args.cost:
        out = cost_table()
        if args.json is not None:
            args.json.write_text(json.dumps(out, indent=2) + "\n")
        return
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
