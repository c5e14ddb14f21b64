"""The robustness study of docs/robustness.md: `python docs/make_robustness.py [--runs 200]`.

For each horizon (the paper's 5 steps, and 10) and noise level, one `formation-mpc sweep`
of single, dual and hybrid on the turn and curved paths, then one table of success rate,
deviation and time to goal per cell. Writes the sweeps under results/robustness/ (a
rerun resumes them) and the table to docs/robustness_table.md.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

# noise level sigma -> settings: sigma in m for positions, rad for headings, m/s for speed,
# 2 sigma in m/s^2 and rad/s for the actuation
LEVELS = (0.005, 0.02, 0.05)
# the paper's Table I, and the same with a 0.5 s horizon
SETUPS = {"5": [], "10": ["mpc.horizon=10"]}


def overrides(sigma: float) -> list[str]:
    return [
        f"noise.initial_position_std={sigma}",
        f"noise.initial_heading_std={sigma}",
        f"noise.measurement_position_std={sigma}",
        f"noise.measurement_heading_std={sigma}",
        f"noise.measurement_speed_std={sigma}",
        f"noise.actuation_std={2 * sigma}",
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("results/robustness"))
    args = parser.parse_args()
    rows = []
    for horizon, extra in SETUPS.items():
        for sigma in LEVELS:
            out = args.out / (f"sigma_{sigma}" if not extra else f"T{horizon}_sigma_{sigma}")
            command = [
                "formation-mpc", "sweep", "--strategies", "single,dual,hybrid", "--paths", "turn,curved",
                "--runs", str(args.runs), "--seed", "2026", "--out", str(out), "--resume",
            ]
            for item in overrides(sigma) + extra:
                command += ["--set", item]
            print(" ".join(command), file=sys.stderr)
            subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
            with open(out / "summary.csv", newline="") as handle:
                for row in csv.DictReader(handle):
                    rows.append((horizon, sigma, row))
    lines = [
        "| horizon T | noise sigma | path | strategy | runs | success rate [95%] | deviation mean (m) [95%] "
        "| deviation max (m) [95%] | time to goal (s) [95%] |",
        "|---:|---:|---|---|---:|---|---|---|---|",
    ]

    def cell(row: dict, key: str, digits: int) -> str:
        mean = row.get(f"{key}_mean") if key != "success_rate" else row["success_rate"]
        low = row.get(f"{key}_low") if key != "success_rate" else row["success_rate_low"]
        high = row.get(f"{key}_high") if key != "success_rate" else row["success_rate_high"]
        if not mean:
            return "n/a"
        if not low or not high:
            return f"{float(mean):.{digits}f}"
        return f"{float(mean):.{digits}f} [{float(low):.{digits}f}, {float(high):.{digits}f}]"

    for horizon, sigma, row in sorted(rows, key=lambda r: (r[2]["path"], int(r[0]), r[1], r[2]["strategy"])):
        lines.append(
            f"| {horizon} | {sigma} | {row['path']} | {row['strategy']} | {row['runs']} | "
            f"{cell(row, 'success_rate', 2)} | "
            f"{cell(row, 'formation_deviation_mean_m', 4)} | {cell(row, 'formation_deviation_max_m', 3)} | "
            f"{cell(row, 'time_to_goal_s', 2)} |"
        )
    table = Path(__file__).parent / "robustness_table.md"
    table.write_text("\n".join(lines) + "\n")
    print(table.read_text())


if __name__ == "__main__":
    main()
