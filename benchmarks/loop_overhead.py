"""What the simulation loop costs around the compiled team step and the safety filter (CPU medians).

For a scenario (default: dual curved, dense backend, warm) this reports, as
medians of ``--repeats`` runs in one process, measured in CPU time
(``time.process_time``):

* ``run_ms``: one ``Simulation(scenario).run()`` (the scenario built once);
* ``simulate_ms``: one ``simulate(strategy, path)`` (scenario build and metrics included);
* the real-time factors of both (simulated time over CPU time);
* ``loop_us_per_step``: the loop's own Python per control step, that is the
  run's CPU time less the time inside the compiled team step and inside the
  safety layer's filter, over the number of steps (both timed by wrapping
  them, so the wrappers' own cost is counted in those two, not in the loop).

    PYTHONPATH=src python benchmarks/loop_overhead.py [--strategy dual] [--path curved] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import formation_mpc.core.team_step as team_step_module
from formation_mpc.api import simulate
from formation_mpc.experiments.targets import build_scenario, resolve_settings
from formation_mpc.sim.simulation import Simulation


def _median_cpu_s(call, repeats: int) -> float:
    """Median CPU seconds of ``call()`` over ``repeats`` runs (after one warm run)."""
    call()
    times = []
    for _ in range(repeats):
        start = time.process_time()
        call()
        times.append(time.process_time() - start)
    return float(np.median(times))


def loop_share(scenario, repeats: int) -> dict[str, float]:
    """Per-step CPU (us) of the whole step, the team step, the filter, and the rest (the loop's Python)."""
    spent = {"team": 0.0, "filter": 0.0}
    plain = team_step_module.team_step

    def timed_team_step(*args):
        start = time.process_time()
        plain(*args)
        spent["team"] += time.process_time() - start

    rows = []
    team_step_module.team_step = timed_team_step  # TeamCore picks it up when a run starts
    try:
        for r in range(repeats + 1):
            spent["team"] = spent["filter"] = 0.0
            sim = Simulation(scenario)
            inner = sim.safety.filter

            def timed_filter(*args, inner=inner):
                start = time.process_time()
                out = inner(*args)
                spent["filter"] += time.process_time() - start
                return out

            sim.safety.filter = timed_filter
            start = time.process_time()
            log = sim.run()
            total = time.process_time() - start
            if r:  # the first run warms
                rows.append((total, spent["team"], spent["filter"], log.steps))
    finally:
        team_step_module.team_step = plain
    total, team, filt, steps = (np.median([row[c] for row in rows]) for c in range(4))
    per = 1e6 / steps
    return {
        "step_us": total * per,
        "team_step_us": team * per,
        "filter_us": filt * per,
        "loop_us_per_step": (total - team - filt) * per,
    }


def measure(strategy: str, path: str, repeats: int) -> dict[str, float]:
    """The figures of the module docstring for one scenario."""
    scenario = build_scenario(resolve_settings(strategy, None, []), path)
    log = Simulation(scenario).run()
    sim_s = log.steps * scenario.settings.mpc.dt
    run_s = _median_cpu_s(lambda: Simulation(scenario).run(), repeats)
    api_s = _median_cpu_s(lambda: simulate(strategy=strategy, path=path), repeats)
    return {
        "strategy": strategy,
        "path": path,
        "steps": log.steps,
        "sim_time_s": sim_s,
        "run_ms": run_s * 1e3,
        "run_rtf": sim_s / run_s,
        "simulate_ms": api_s * 1e3,
        "simulate_rtf": sim_s / api_s,
        **loop_share(scenario, repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strategy", default="dual")
    parser.add_argument("--path", default="curved")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    row = measure(args.strategy, args.path, args.repeats)
    for key, value in row.items():
        print(f"{key:>18}: {value:.2f}" if isinstance(value, float) else f"{key:>18}: {value}")
    if args.json:
        args.json.write_text(json.dumps(row, indent=2) + "\n")


if __name__ == "__main__":
    main()
