"""The team step's speed in this tree against an older commit, side by side in one process.

The older tree (``--before``, a git ref) is exported to a temporary folder as
the package ``formation_mpc_before`` (its imports renamed), so both versions
run in this process, alternately, on the same scenarios. Figures are CPU time
medians (``time.process_time``) over ``--repeats`` alternations:

* per-robot step (CPU): every compiled team-step call of the six paper
  scenarios recorded, then replayed on fresh copies of its arguments, CPU
  time over the number of robots, median over the calls;
* per-robot step (wall): the same from the runs' own ``log.step_times_s``;
* ``Simulation.run`` real-time factor of dual curved at each horizon;
* ``simulate()`` real-time factor of dual curved (the default horizon);
* ``Simulation.run`` real-time factor of seeded noisy runs (measurement noise, actuation
  noise, the ``[estimator]``) and of the hybrid strategy on the composite path;
* 1000 robots in a grid on a straight aisle, safety filter off: the team step
  per control step.

Usage::

    PYTHONPATH=src python benchmarks/compare_before_after.py --before main [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import copy
import importlib
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = [(s, p) for s in ("single", "dual") for p in ("straight", "curved", "turn")]


def copy_step_arguments(args: tuple) -> tuple:
    """A team-step call's arguments, deep-copied but for its QP buffers (the last one).

    The team step overwrites those buffers at every QP, and DAQP's set-up
    workspace among them must stay the run's own: a copy of its words is never
    used (the solve falls back to ``daqp_quadprog``), so a replay on copies
    would time another solve than the run's.
    """
    return (*copy.deepcopy(args[:-1]), args[-1])


def team_step_module(package: str):  # noqa: ANN201 - a module
    """``package``'s module of ``team_step``: ``control.team_step`` (``core.team_step`` before)."""
    try:
        return importlib.import_module(f"{package}.control.team_step")
    except ModuleNotFoundError:
        return importlib.import_module(f"{package}.core.team_step")


def export_before(ref: str, into: Path, name: str = "formation_mpc_before") -> str:
    """Export ``src/formation_mpc`` at ``ref`` into ``into/<name>``; the package name."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "src/formation_mpc"], check=True,
                         capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    package = into / name
    (into / "src" / "formation_mpc").rename(package)
    for path in package.rglob("*.py"):
        path.write_text(re.sub(r"\bformation_mpc\b", name, path.read_text()))
    return name


class Version:
    """One version of the package: its modules for building and running scenarios."""

    def __init__(self, package: str) -> None:
        self.name = package
        self.schema = importlib.import_module(f"{package}.settings.schema")
        self.scenarios = importlib.import_module(f"{package}.world.scenarios")
        self.simulation = importlib.import_module(f"{package}.sim.simulation")
        self.api = importlib.import_module(f"{package}.api")

    def scenario(self, strategy: str, path: str, overrides: list[str]):  # noqa: ANN201
        return self.scenarios.build_scenario(self.schema.resolve_settings(strategy, None, overrides), path)

    def run(self, scenario, duration_s: float | None = None, seed: int | None = None) -> tuple[float, object]:  # noqa: ANN001
        """CPU seconds of one ``Simulation.run`` (seeded by ``seed``) and its log."""
        sim = self.simulation.Simulation(scenario, duration_s=duration_s, seed=seed)
        t = time.process_time()
        log = sim.run()
        return time.process_time() - t, log

    def simulate(self, strategy: str, path: str, overrides: list[str]) -> tuple[float, object]:
        t = time.process_time()
        log = self.api.simulate(strategy=strategy, path=path, overrides=overrides).log
        return time.process_time() - t, log


    def record_team_steps(self, scenario) -> list:  # noqa: ANN001
        """The arguments of every team-step call of one run (deep copies)."""
        module = team_step_module(self.name)
        real, calls = module.team_step, []

        def recording(*args):  # noqa: ANN002, ANN202
            calls.append(copy_step_arguments(args))
            return real(*args)

        module.team_step = recording
        try:
            sim = self.simulation.Simulation(scenario)
            sim.compiled_loop = False  # (the compiled loop calls the team step from compiled code)
            sim.run()
        finally:
            module.team_step = real
        return calls

    def replay(self, calls: list) -> list[float]:
        """CPU seconds of each recorded team-step call, replayed on fresh copies, over the robots."""
        step = team_step_module(self.name).team_step
        out = []
        for args in calls:
            fresh = copy_step_arguments(args)
            t = time.process_time_ns()
            step(*fresh)
            out.append((time.process_time_ns() - t) * 1e-9 / args[2][0].shape[0])
        return out


def simulated_s(log) -> float:  # noqa: ANN001
    return log.steps * float(log.t[1] - log.t[0])


def measure(versions: list[Version], repeats: int, quick: bool) -> dict[str, dict[str, float]]:
    """Every figure for every version (medians over the alternations)."""
    horizons = (5, 10) if quick else (5, 10, 20, 40)
    figures: dict[str, dict[str, list[float]]] = {v.name: {} for v in versions}

    def add(v: Version, key: str, value: float) -> None:
        figures[v.name].setdefault(key, []).append(value)

    cases = {v.name: {(s, p): v.scenario(s, p, []) for s, p in PAPER} for v in versions}
    for T in horizons:
        for v in versions:
            cases[v.name][("dual", f"curved T={T}")] = v.scenario("dual", "curved", [f"mpc.horizon={T}"])
    noisy = {"measurement noise 1 cm, dual curved": ("curved", ["noise.measurement_position_std=0.01"]),
             "actuation noise 0.1, dual turn": ("turn", ["noise.actuation_std=0.1"]),
             "[estimator] on, 2 cm noise, dual curved": (
                 "curved", ["estimator.enabled=true", "noise.measurement_position_std=0.02",
                            "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04"])}
    for v in versions:
        for name, (path, overrides) in noisy.items():
            cases[v.name][("dual", name)] = v.scenario("dual", path, overrides)
    for v in versions:
        cases[v.name][("hybrid", "composite")] = v.scenario("hybrid", "composite", [])
    grid = ['formation.shape="grid:25x40:0.5"', "safety.filter=false"]
    big = {v.name: v.scenario("dual", "straight", grid) for v in versions}
    for v in versions:  # warm: compile or load every kernel
        v.run(cases[v.name][("dual", "curved")])
        v.simulate("dual", "curved", [])
    recorded = {v.name: [c for s, p in PAPER for c in v.record_team_steps(cases[v.name][(s, p)])]
                for v in versions}
    for _ in range(repeats):
        for v in versions:
            per_robot = float(np.median(v.replay(recorded[v.name])))
            add(v, "per-robot step, paper scenarios (us, CPU)", per_robot * 1e6)
            steps = []
            for s, p in PAPER:
                _cpu, log = v.run(cases[v.name][(s, p)])
                steps.extend(np.asarray(log.step_times_s).ravel())
            add(v, "per-robot step, paper scenarios (us, wall)", float(np.median(steps)) * 1e6)
            for T in horizons:
                cpu, log = v.run(cases[v.name][("dual", f"curved T={T}")])
                add(v, f"dual curved T={T}, Simulation.run (x real time)", simulated_s(log) / cpu)
            cpu, log = v.simulate("dual", "curved", [])
            add(v, "dual curved, simulate() (x real time)", simulated_s(log) / cpu)
            for name in noisy:  # seeded: every version draws the same noise
                cpu, log = v.run(cases[v.name][("dual", name)], seed=7)
                add(v, f"{name}, Simulation.run (x real time)", simulated_s(log) / cpu)
            cpu, log = v.run(cases[v.name][("hybrid", "composite")])
            add(v, "hybrid composite, Simulation.run (x real time)", simulated_s(log) / cpu)
            if not quick:
                _cpu, log = v.run(big[v.name], duration_s=0.3)
                step = float(np.median(np.asarray(log.step_times_s).sum(axis=1)))
                add(v, "1000 robots: team step per control step (ms, wall)", step * 1e3)
    return {name: {k: float(np.median(x)) for k, x in f.items()} for name, f in figures.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default=["main"], nargs="+", help="git refs of older trees")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="horizons 5 and 10 only, no 1000 robots")
    ns = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        packages = [export_before(ref, Path(tmp), f"formation_mpc_before{k}")
                    for k, ref in enumerate(ns.before)]
        sys.path.insert(0, tmp)
        import warnings

        warnings.simplefilter("ignore")
        versions = [Version(p) for p in packages] + [Version("formation_mpc")]
        result = measure(versions, ns.repeats, ns.quick)
    names = [*ns.before, "this tree"]
    print(f"CPU time medians over {ns.repeats} alternations")
    print(f"{'figure':<52}" + "".join(f"{n[:10]:>12}" for n in names))
    for key in result["formation_mpc"]:
        print(f"{key:<52}" + "".join(f"{result[v.name][key]:>12.1f}" for v in versions))


if __name__ == "__main__":
    main()
