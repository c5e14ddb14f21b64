"""The warehouse preset against the paper's settings: `python docs/make_warehouse.py [--runs 200]`.

Under 2 cm and 0.02 rad of measurement noise and 0.04 of actuation noise, one
`formation-mpc sweep` per configuration and formation (the square and a 3x2 grid) over
the paths the study tuned on (turn, curved, composite) and one it never saw
(docs/paths/right.csv, a right-angle right turn).
Each configuration gets the same seeds. A run succeeds when it reached the goal, did not
abort and no two bodies touched (centres never closer than 2 x 0.15 m). Writes the sweeps
under results/warehouse/ (a rerun resumes them) and the table to docs/warehouse_table.md.
"""

from __future__ import annotations

import argparse
import csv
import os
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
NOISE = [
    "noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04",
]
# the study's paths, and one it never saw (docs/paths also has uturn.csv, slalom.csv and
# zigzag.csv, checked by hand)
PATHS = ["turn", "curved", "composite", str(HERE / "paths" / "right.csv")]
FORMATIONS = {"square": "square", "grid3x2": "grid:3x2:0.5"}
RADIUS_M = 0.15
DEVIATION_M = 0.15


def configurations(preset: list[str], runs: int, paper_runs: int) -> dict[str, tuple[str, list[str], int]]:
    """Label -> (strategies, extra options, runs): the warehouse controller and the paper's Table I."""
    return {
        "warehouse": ("dual", preset, runs),
        "paper": ("single,dual", [], paper_runs),
    }


def sweep(
    out: Path, strategies: str, extra: list[str], shape: str, runs: int, workers: int, run: bool = True
) -> list[dict]:
    command = [
        sys.executable, "-m", "formation_mpc.cli", "sweep", "--strategies", strategies,
        "--paths", ",".join(PATHS), "--runs", str(runs), "--seed", "2027", "--out", str(out), "--resume",
        "--workers", str(workers), *extra,
    ]
    for item in [*NOISE, f'formation.shape="{shape}"']:
        command += ["--set", item]
    print(" ".join(command), file=sys.stderr)
    if run:
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    with open(out / "sweep.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def reference_times(shape: str) -> dict[str, float]:
    """The paper's single leader without noise: time to goal on every path (s).

    Where it does not reach the goal with ``shape``, its time with the square stands in
    (as in ``formation-mpc tune``).
    """
    from formation_mpc.api import simulate

    out = {}
    for p in PATHS:
        m = simulate(strategy="single", path=p, overrides=[f'formation.shape="{shape}"']).metrics
        if m["time_to_goal_s"] is None:
            m = simulate(strategy="single", path=p).metrics
        out[m["path"]] = m["time_to_goal_s"]
    return out


def cell(rows: list[dict], reference: float | None) -> dict:
    from formation_mpc.experiments.intervals import wilson_interval

    n = len(rows)
    contact = [float(r["min_pair_distance_m"]) < 2 * RADIUS_M for r in rows]
    ok = [r["outcome"] == "goal" and not c for r, c in zip(rows, contact, strict=True)]
    dev = np.array([float(r["formation_deviation_max_m"]) for r in rows])
    times = [float(r["time_to_goal_s"]) for r, good in zip(rows, ok, strict=True) if good]
    mean_t = float(np.mean(times)) if times else None
    w = wilson_interval(sum(ok), n)
    return {
        "runs": n, "success": sum(ok), "rate": w.estimate, "low": w.low, "contacts": sum(contact),
        "aborts": sum(r["outcome"] == "aborted" for r in rows),
        "dev_ok": float(np.mean(dev <= DEVIATION_M)), "dev_p95": float(np.percentile(dev, 95)),
        "time": mean_t, "reference": reference,
        "ratio": mean_t / reference if mean_t is not None and reference else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--paper-runs", type=int, default=200, help="runs per cell of the paper's settings")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--table-only", action="store_true", help="read the finished sweeps, run nothing")
    parser.add_argument("--out", type=Path, default=Path("results/warehouse"))
    parser.add_argument(
        "--warehouse", default="--preset warehouse",
        help="options that select the warehouse controller, one string (default: '--preset warehouse')",
    )
    args = parser.parse_args()
    lines = [
        "| configuration | formation | path | strategy | runs | success (95% Wilson lower bound) | contacts "
        "| aborts | deviation max <= 0.15 m | deviation max p95 (m) | time to goal (s) "
        "| paper single, no noise (s) "
        "| ratio |",
        "|---|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for form, shape in FORMATIONS.items():
        refs = reference_times(shape)
        setups = configurations(shlex.split(args.warehouse), args.runs, args.paper_runs)
        for label, (strategies, extra, runs) in setups.items():
            out = args.out / f"{label}_{form}"
            rows = sweep(out, strategies, extra, shape, runs, args.workers, run=not args.table_only)
            groups: dict[tuple[str, str], list[dict]] = {}
            for r in rows:
                groups.setdefault((r["path"], r["strategy"]), []).append(r)
            for (path, strategy), members in groups.items():
                c = cell(members, refs.get(path))
                time = "n/a" if c["time"] is None else f"{c['time']:.2f}"
                ratio = "n/a" if c["ratio"] is None else f"{c['ratio']:.3f}"
                reference = "n/a" if c["reference"] is None else f"{c['reference']:.2f}"
                lines.append(
                    f"| {label} | {shape} | {path} | {strategy} | {c['runs']} | "
                    f"{c['rate']:.3f} ({c['low']:.3f}) | {c['contacts']} | {c['aborts']} | "
                    f"{c['dev_ok']:.3f} | "
                    f"{c['dev_p95']:.3f} | {time} | {reference} | {ratio} |"
                )
    table = HERE / "warehouse_table.md"
    table.write_text("\n".join(lines) + "\n")
    print(table.read_text())


if __name__ == "__main__":
    main()
