"""Regenerate tests/data/golden_paper_metrics.json: `python tests/update_golden.py`.

Run it only when a change is meant to move the results, and say so in the commit.
"""

from __future__ import annotations

import json
from pathlib import Path

from formation_mpc import simulate

KEYS = (
    "outcome", "time_to_goal_s", "formation_deviation_mean_m", "formation_deviation_max_m",
    "tracking_error_mean_m", "tracking_error_max_m", "min_pair_distance_m", "solver_failures",
)
TOLERANCES = {
    "time_to_goal_s": {"abs": 0.1},
    "formation_deviation_mean_m": {"rel": 0.02, "abs": 1e-4},
    "formation_deviation_max_m": {"rel": 0.05, "abs": 1e-3},
    "tracking_error_mean_m": {"rel": 0.05, "abs": 1e-4},
    "tracking_error_max_m": {"rel": 0.05, "abs": 1e-3},
    "min_pair_distance_m": {"rel": 0.02, "abs": 1e-3},
}


def main() -> None:
    runs = {}
    for strategy in ("single", "dual"):
        for path in ("straight", "turn", "curved"):
            m = simulate(strategy=strategy, path=path).metrics
            runs[f"{strategy}/{path}"] = {k: m[k] for k in KEYS}
    out = Path(__file__).parent / "data" / "golden_paper_metrics.json"
    out.write_text(json.dumps({"tolerances": TOLERANCES, "runs": runs}, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
