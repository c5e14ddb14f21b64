"""The paper's findings judged from many seeded runs: holds, does not hold, or undecided.

Each finding says one strategy has the smaller value of a metric on a path
(:func:`formation_mpc.outputs.report.paper_findings` lists them). From ``N``
runs of each strategy, the difference of the two means (the larger one's
minus the smaller one's, as the claim orders them) gets Welch's 95% interval:

* **holds**: the whole interval lies above the resolution;
* **does not hold**: the whole interval lies below it (the order is the other
  way, or the two are equal to within the resolution);
* **undecided**: the interval reaches across it; more runs could decide.

Time to goal is compared over the runs that reached the goal. A strategy
with no such run is slower than one with some: the finding on time then
holds or does not hold from that alone. Pure: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from formation_mpc.experiments.intervals import Interval, t_interval

HOLDS, FAILS, UNDECIDED = "holds", "does not hold", "undecided"


@dataclass(frozen=True)
class Judgement:
    """One finding judged from runs.

    Attributes
    ----------
    key, path, claim : str
        Which finding, on which path, in words.
    verdict : str
        ``"holds"``, ``"does not hold"`` or ``"undecided"``.
    difference : Interval
        The claim's larger mean minus its smaller mean, with Welch's
        interval (the metric's unit); estimate None when it cannot be formed.
    single, dual : Interval
        Each strategy's mean with its t interval.
    evidence : str
        The numbers in words.
    """

    key: str
    path: str
    claim: str
    verdict: str
    difference: Interval
    single: Interval
    dual: Interval
    evidence: str


def welch_interval(a: list[float], b: list[float], confidence: float = 0.95) -> Interval:
    """``mean(a) - mean(b)`` with Welch's t interval (unequal variances).

    With no spread in either sample the interval is the point itself; with
    fewer than two values in a sample that has spread, no interval.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size == 0 or y.size == 0:
        return Interval(0, None, None, None)
    d = float(np.mean(x) - np.mean(y))
    vx = float(np.var(x, ddof=1)) / x.size if x.size > 1 else 0.0
    vy = float(np.var(y, ddof=1)) / y.size if y.size > 1 else 0.0
    n = int(x.size + y.size)
    if vx + vy == 0.0:
        if (x.size < 2 and y.size < 2):
            return Interval(n, d, None, None)
        return Interval(n, d, d, d)
    parts = [(v, s) for v, s in ((vx, x.size), (vy, y.size)) if s > 1]
    dof = (vx + vy) ** 2 / sum(v * v / (s - 1) for v, s in parts)
    half = float(stats.t.ppf(0.5 + 0.5 * confidence, dof)) * math.sqrt(vx + vy)
    return Interval(n, d, d - half, d + half)


def verdict(difference: Interval, resolution: float) -> str:
    """Holds, does not hold or undecided from the interval of ``larger - smaller`` (see the module)."""
    if difference.low is None or difference.high is None:
        return UNDECIDED
    if difference.low > resolution:
        return HOLDS
    if difference.high <= resolution:
        return FAILS
    return UNDECIDED


def _values(rows: list[dict[str, Any]], metric: str) -> list[float]:
    return [float(r[metric]) for r in rows if r.get(metric) is not None]


def judge(
    rows: Iterable[dict[str, Any]],
    time_resolution_s: float = 1e-6,
    deviation_resolution_m: float = 1e-4,
    confidence: float = 0.95,
) -> list[Judgement]:
    """Judge every finding of the paper from run rows (``strategy``, ``path`` and the metrics).

    The findings and their order are those of
    :func:`formation_mpc.outputs.report.paper_findings`.
    """
    from formation_mpc.outputs.report import _claims

    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["strategy"], r["path"]), []).append(r)
    out = []
    for claim in _claims():
        resolution = time_resolution_s if claim.metric == "time_to_goal_s" else deviation_resolution_m
        for path in claim.paths:
            missing = [s for s in ("single", "dual") if (s, path) not in cells]
            if missing:
                empty = Interval(0, None, None, None)
                note = f"no {' and '.join(missing)} runs on this path"
                out.append(Judgement(claim.key, path, claim.claim, UNDECIDED, empty, empty, empty, note))
                continue
            single = _values(cells[("single", path)], claim.metric)
            dual = _values(cells[("dual", path)], claim.metric)
            small, large = (single, dual) if claim.smaller == "single" else (dual, single)
            diff = welch_interval(large, small, confidence)
            verdict_ = verdict(diff, resolution)
            note = ""
            if claim.metric == "time_to_goal_s" and (not small or not large):
                # no run reached the goal: infinitely slow
                verdict_ = UNDECIDED if not small and not large else (HOLDS if small else FAILS)
                note = " (no run of " + ("either" if not small and not large else
                                        ("single" if not single else "dual")) + " reached the goal)"
            s_int, d_int = t_interval(single, confidence), t_interval(dual, confidence)
            digits, unit = claim.digits, claim.unit
            evidence = (
                f"single {show_interval(s_int, digits)} {unit}, dual {show_interval(d_int, digits)} {unit}; "
                f"difference {show_interval(diff, digits)}{note}"
            )
            out.append(Judgement(claim.key, path, claim.claim, verdict_, diff, s_int, d_int, evidence))
    return out


def show_interval(interval: Interval, digits: int) -> str:
    """``mean [low, high]`` (``n/a`` without values)."""
    if interval.estimate is None:
        return "n/a"
    if interval.low is None or interval.high is None:
        return f"{interval.estimate:.{digits}f}"
    return f"{interval.estimate:.{digits}f} [{interval.low:.{digits}f}, {interval.high:.{digits}f}]"
