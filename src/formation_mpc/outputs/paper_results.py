"""The paper's published figures (Tables II and III), for side-by-side comparison."""

from __future__ import annotations

# time to reach the goal (s), Table II
PAPER_TIME_TO_GOAL_S: dict[tuple[str, str], float] = {
    ("single", "straight"): 12.1,
    ("single", "turn"): 14.8,
    ("single", "curved"): 14.1,
    ("dual", "straight"): 21.7,
    ("dual", "turn"): 19.4,
    ("dual", "curved"): 22.8,
}

# formation deviation from 0.5 m, (mean, max) in m, Table III
PAPER_DEVIATION_M: dict[tuple[str, str], tuple[float, float]] = {
    ("single", "straight"): (0.0469, 0.2150),
    ("single", "turn"): (0.0706, 0.4019),
    ("single", "curved"): (0.1007, 0.4794),
    ("dual", "straight"): (0.0362, 0.0768),
    ("dual", "turn"): (0.0621, 0.4674),
    ("dual", "curved"): (0.0590, 0.1372),
}
