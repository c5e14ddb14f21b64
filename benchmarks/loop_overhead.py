"""What the simulation loop costs around the compiled team step and the safety filter (CPU medians).

For a scenario (default: dual curved, dense backend, warm) this reports, as
medians of ``--repeats`` runs in one process, measured in CPU time
(``time.process_time``):

* ``run_ms``: one ``Simulation(scenario).run()`` (the scenario built once);
* ``simulate_ms``: one ``simulate(strategy, path)`` (scenario build and metrics included);
* the real-time factors of both (simulated time over CPU time);
* ``loop_us_per_step``: the loop's own cost per control step, that is the
  run's CPU time less the time inside the compiled team step and inside the
  safety filter, over the number of steps. A tree with the compiled loop
  (``sim/run_kernel.py``) times both itself, per step, on the clock of
  ``time.perf_counter`` (the log's ``step_times_s`` and ``filter_times_s``); its
  loop is then the plant and log kernel, the Python of the few calls into
  the compiled loop, the planner's construction of the core at the first step
  and the log's copies. An older tree's are timed by wrapping them (the
  wrappers' own cost, about 1 us a step each, is counted in those two);
* ``planner_us``, part of the loop: the planner's Python around the team step
  (``TeamPlanner.plan`` less the team step, timed by a third wrapper; 0 in the
  compiled loop), and ``simulation_us``, the rest: the simulation's own
  (plant, monitor, recorder, end checks).

With ``--before REF`` the same figures of an older commit (exported as the
package ``formation_mpc_before``, as ``compare_before_after.py`` does) are
measured in the same process, the two trees alternating run by run.

    PYTHONPATH=src python benchmarks/loop_overhead.py [--strategy dual] [--path curved] [--before REF]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_before_after import export_before, team_step_module  # noqa: E402


class Tree:
    """One version of the package and the scenario under test in it."""

    def __init__(self, package: str, strategy: str, path: str) -> None:
        self.package = package
        self.strategy, self.path = strategy, path
        self.team_step = team_step_module(package)
        self.Simulation = importlib.import_module(f"{package}.sim.simulation").Simulation
        self.simulate = importlib.import_module(f"{package}.api").simulate
        targets = importlib.import_module(f"{package}.experiments.targets")
        self.scenario = targets.build_scenario(targets.resolve_settings(strategy, None, []), path)

    def run_cpu_s(self) -> float:
        start = time.process_time()
        self.Simulation(self.scenario).run()
        return time.process_time() - start

    def simulate_cpu_s(self) -> float:
        start = time.process_time()
        self.simulate(strategy=self.strategy, path=self.path)
        return time.process_time() - start

    def split(self) -> tuple[float, float, float, float, int]:
        """One run's CPU seconds: in all, in the team step, in the filter, in the planner; and its steps.

        A tree with the compiled loop times its team steps and filter calls
        itself (the log's ``step_times_s`` and ``filter_times_s``, on the
        clock of ``time.perf_counter``): its planner has no Python left. An
        older tree's are timed by wrapping them.
        """
        sim = self.Simulation(self.scenario)
        if getattr(sim, "compiled_loop", False):
            start = time.process_time()
            log = sim.run()
            total = time.process_time() - start
            team = float(log.step_times_s.sum())
            return total, team, float(log.filter_times_s.sum()), team, log.steps
        return self._split_wrapped()

    def _split_wrapped(self) -> tuple[float, float, float, float, int]:
        spent = {"team": 0.0, "filter": 0.0, "plan": 0.0}
        plain = self.team_step.team_step
        planner = importlib.import_module(f"{self.package}.control.team").TeamPlanner
        plan = planner.plan

        def timed_plan(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            start = time.process_time()
            out = plan(*args, **kwargs)
            spent["plan"] += time.process_time() - start
            return out

        def timed_team_step(*args):  # noqa: ANN002, ANN202
            start = time.process_time()
            plain(*args)
            spent["team"] += time.process_time() - start

        self.team_step.team_step = timed_team_step  # TeamCore picks it up when a run starts
        planner.plan = timed_plan
        try:
            sim = self.Simulation(self.scenario)
            inner = sim.safety.filter

            def timed_filter(*args):  # noqa: ANN002, ANN202
                start = time.process_time()
                out = inner(*args)
                spent["filter"] += time.process_time() - start
                return out

            sim.safety.filter = timed_filter
            start = time.process_time()
            log = sim.run()
            total = time.process_time() - start
        finally:
            self.team_step.team_step = plain
            planner.plan = plan
        return total, spent["team"], spent["filter"], spent["plan"], log.steps


def measure(trees: list[Tree], repeats: int) -> dict[str, dict[str, float]]:
    """The figures of the module docstring for every tree, the trees alternating (medians)."""
    rows: dict[str, dict[str, list[float]]] = {t.package: {} for t in trees}
    for t in trees:  # warm: compile or load every kernel
        t.run_cpu_s()
        t.simulate_cpu_s()
        t.split()
    steps = {t.package: t.Simulation(t.scenario).run().steps for t in trees}
    for _ in range(repeats):
        for t in trees:
            row = rows[t.package]
            sim_s = steps[t.package] * t.scenario.settings.mpc.dt
            run_s, api_s = t.run_cpu_s(), t.simulate_cpu_s()
            total, team, filt, plan, n = t.split()
            per = 1e6 / n
            for key, value in (("run_ms", run_s * 1e3), ("run_rtf", sim_s / run_s),
                               ("simulate_ms", api_s * 1e3), ("simulate_rtf", sim_s / api_s),
                               ("step_us", total * per), ("team_step_us", team * per),
                               ("filter_us", filt * per), ("loop_us_per_step", (total - team - filt) * per),
                               ("planner_us", (plan - team) * per),
                               ("simulation_us", (total - plan - filt) * per)):
                row.setdefault(key, []).append(value)
    return {name: {"steps": steps[name], **{k: float(np.median(v)) for k, v in r.items()}}
            for name, r in rows.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strategy", default="dual")
    parser.add_argument("--path", default="curved")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--before", default=None, help="git ref of an older tree to measure alongside")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        packages = ["formation_mpc"]
        if args.before:

            sys.path.insert(0, tmp)
            packages.insert(0, export_before(args.before, Path(tmp)))
        import warnings

        warnings.simplefilter("ignore")
        trees = [Tree(p, args.strategy, args.path) for p in packages]
        result = measure(trees, args.repeats)
    names = [args.before, "this tree"] if args.before else ["this tree"]
    print(f"{args.strategy} {args.path}: CPU medians of {args.repeats} runs" +
          (", the trees alternating" if args.before else ""))
    print(f"{'':>18}" + "".join(f"{n[:12]:>14}" for n in names))
    for key in result["formation_mpc"]:
        print(f"{key:>18}" + "".join(f"{result[p][key]:>14.2f}" for p in packages))
    if args.json:
        args.json.write_text(json.dumps({n: result[p] for n, p in zip(names, packages, strict=True)},
                                        indent=2) + "\n")


if __name__ == "__main__":
    main()
