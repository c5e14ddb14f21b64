"""Simulation logs of this tree against an older commit, field by field, bit for bit.

The older tree (``--before``, a git ref) is exported as the package
``formation_mpc_before`` (see ``compare_before_after.py``) and both run the
same scenarios in one process: the six paper scenarios, hybrid composite, and
runs with measurement and actuation noise (seeded), control delay, the
stopped-robot and slowed-robot faults, the state estimator, the safety filter
off, a run that goes on through contacts, and grid teams of 16 and 100 robots
(the latter past the size at which the filter searches its pairs on a cell
grid). Every array of the two ``RunLog`` objects (states, inputs, references,
predictions, progress, iterations, fallbacks, modes, blend, asked inputs,
infeasible steps) and the outcome, abort reason and times to goal must be
equal; wall times are not compared. Exit status 1 on any difference.

    PYTHONPATH=src python benchmarks/compare_logs.py --before 929bea2
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_before_after import Version, export_before  # noqa: E402

NOISE = ["noise.measurement_position_std=0.01", "noise.measurement_heading_std=0.01",
         "noise.measurement_speed_std=0.02", "noise.actuation_std=0.05"]
CASES = [  # name, strategy, path, overrides, duration (s) or None
    ("single straight", "single", "straight", [], None),
    ("single curved", "single", "curved", [], None),
    ("single turn", "single", "turn", [], None),
    ("dual straight", "dual", "straight", [], None),
    ("dual curved", "dual", "curved", [], None),
    ("dual turn", "dual", "turn", [], None),
    ("hybrid composite", "hybrid", "composite", [], None),
    ("dual curved, noise", "dual", "curved", NOISE, None),
    ("dual curved, noise + delay", "dual", "curved", [*NOISE, "noise.control_delay_steps=2"], None),
    ("dual curved, stopped robot", "dual", "curved", ["faults.stop_robot=2", "faults.stop_time_s=3.0"], None),
    ("dual curved, stop at once", "dual", "curved",
     ["faults.stop_robot=1", "faults.stop_time_s=2.0", "faults.stop_decel=0.0"], None),
    ("dual turn, slowed robot", "dual", "turn", ["faults.slow_robot=3", "faults.slow_v_max=0.4"], None),
    ("dual curved, estimator + noise", "dual", "curved", [*NOISE, "estimator.enabled=true"], None),
    ("dual curved, filter off", "dual", "curved", ["safety.filter=false"], None),
    ("dual curved, no avoidance", "dual", "curved", ["safety.avoidance=false"], None),
    ("dual curved, goes on through contacts", "dual", "curved",
     ["safety.stop_on_contact=false", "safety.filter=false", "safety.avoidance=false"], None),
    ("grid 4x4 straight", "dual", "straight", ['formation.shape="grid:4x4:0.5"'], 4.0),
    ("grid 10x10 straight, noise", "dual", "straight", ['formation.shape="grid:10x10:0.5"', *NOISE], 1.5),
]
FIELDS = ("t", "states", "inputs", "references", "predictions", "progress", "iterations", "fallbacks",
          "qp_failures", "outcome", "abort_reason", "time_to_goal_s", "goal_reached_s", "modes", "blend",
          "mode_switches", "nominal_inputs", "filter_infeasible", "radii")


def differences(a, b) -> list[str]:  # noqa: ANN001
    """The fields in which two logs differ (arrays bit for bit, NaN equal to NaN)."""
    out = []
    for name in FIELDS:
        x, y = getattr(a, name, None), getattr(b, name, None)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            same = x.shape == y.shape and (
                np.array_equal(x, y) if x.dtype == object else np.array_equal(x, y, equal_nan=True)
            )
        else:
            same = x == y
        if not same:
            out.append(name)
    return out


def _largest(a, b, name: str) -> str:  # noqa: ANN001
    """``name``, with the largest absolute difference when both are float arrays of one shape."""
    x, y = np.asarray(getattr(a, name, None)), np.asarray(getattr(b, name, None))
    if x.shape != y.shape or x.dtype.kind != "f" or y.dtype.kind != "f":
        return name
    return f"{name} (up to {np.nanmax(np.abs(x - y)):.1e})"


def run(version: Version, case: tuple, seed: int = 7):  # noqa: ANN001, ANN201
    """One case's log in one version (the run's generator seeded with ``seed``)."""
    _name, strategy, path, overrides, duration = case
    scenario = version.scenario(strategy, path, list(overrides))
    return version.simulation.Simulation(scenario, duration_s=duration, seed=seed).run()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="main", help="git ref of the older tree")
    ns = parser.parse_args()
    warnings.simplefilter("ignore")
    failed = 0
    with tempfile.TemporaryDirectory() as tmp:
        sys.path.insert(0, tmp)
        before = Version(export_before(ns.before, Path(tmp)))
        now = Version("formation_mpc")
        for case in CASES:
            a, b = run(before, case), run(now, case)
            diff = differences(a, b)
            failed += bool(diff)
            status = "DIFFERENT: " + ", ".join(_largest(a, b, name) for name in diff) if diff else "identical"
            print(f"{case[0]:<40} {b.steps:>5} steps  {b.outcome:<10} {status}")
    print(f"\n{len(CASES) - failed} of {len(CASES)} logs bit-identical to {ns.before}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
