"""Regenerate tests/data/golden_paper_metrics.json and print what moved.

    PYTHONPATH=src python tests/update_golden.py           # rewrite the file, print old -> new
    PYTHONPATH=src python tests/update_golden.py --check   # print the differences only, exit 1 if any

Run it only when a change is meant to move the results, and put the printed
table in the commit message. tests/test_golden.py compares every run with the
file: continuous metrics and final states to 1e-6 relative (1e-9 absolute near
zero), time to goal to the step, counts exactly.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from formation_mpc import simulate

GOLDEN_FILE = Path(__file__).parent / "data" / "golden_paper_metrics.json"

# "strategy/path": the six paper scenarios, then the hybrid on the composite route and the full
# eq. 18 variant through the turn
RUNS = (
    *(f"{strategy}/{path}" for strategy in ("single", "dual") for path in ("straight", "turn", "curved")),
    "hybrid/composite",
    "dual-full/turn",
)
EXACT = ("outcome", "steps", "solver_failures", "qp_failures", "qp_solves", "mode_switches")
CONTINUOUS = (
    "time_to_goal_s",
    "formation_deviation_mean_m", "formation_deviation_max_m",
    "shape_error_mean_m", "shape_error_max_m",
    "tracking_error_mean_m", "tracking_error_max_m",
    "min_pair_distance_m", "control_effort", "iterations_mean",
)
TOLERANCES = {
    "rel": 1e-6,
    "abs": 1e-9,
    "note": "continuous metrics and final_states: rel 1e-6 or abs 1e-9; steps (time to goal / dt) and "
            "counts exactly",
}


def golden_values(key: str) -> dict:
    """The stored values of run ``key`` ("strategy/path"), computed now."""
    strategy, path = key.split("/")
    result = simulate(strategy=strategy, path=path)
    m = result.metrics
    out = {k: m[k] for k in EXACT + CONTINUOUS}
    out["final_states"] = result.log.states[-1].tolist()
    return out


def flat(run: dict) -> dict[str, object]:
    """``run`` with the final states spread into one entry per robot and component."""
    out = {k: v for k, v in run.items() if k != "final_states"}
    for i, state in enumerate(run.get("final_states", [])):
        for name, value in zip(("x", "y", "theta", "v"), state, strict=True):
            out[f"final_states[{i}].{name}"] = value
    return out


def differences(old: dict, new: dict) -> list[str]:
    """One line per value that changed between two golden mappings (``runs`` sections)."""
    lines = []
    for key in sorted(set(old) | set(new)):
        a, b = flat(old.get(key, {})), flat(new.get(key, {}))
        for name in sorted(set(a) | set(b), key=lambda n: (n.startswith("final"), n)):
            va, vb = a.get(name, "-"), b.get(name, "-")
            if va == vb:
                continue
            rel = ""
            if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and va != 0:
                rel = f"  ({(vb - va) / abs(va):+.2e} rel)"
            lines.append(f"{key:20s} {name:28s} {va!s:>24} -> {vb!s:<24}{rel}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="print the differences, write nothing")
    args = parser.parse_args(argv)
    old = json.loads(GOLDEN_FILE.read_text())["runs"] if GOLDEN_FILE.exists() else {}
    runs = {key: golden_values(key) for key in RUNS}
    for run in runs.values():
        for name in CONTINUOUS:
            value = run[name]
            if value is not None and not math.isfinite(value):  # pragma: no cover - a broken run
                raise SystemExit(f"{name} is not finite: {value}")
    lines = differences(old, runs)
    print("\n".join(lines) if lines else "no golden value changed")
    if args.check:
        return 1 if lines else 0
    GOLDEN_FILE.write_text(json.dumps({"tolerances": TOLERANCES, "runs": runs}, indent=2) + "\n")
    print(f"wrote {GOLDEN_FILE} ({len(lines)} values changed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
