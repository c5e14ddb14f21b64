"""Confidence intervals for sweep summaries: Student's t for means, Wilson's score for rates."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided confidence interval.

    Attributes
    ----------
    n : int
        Number of observations.
    estimate : float or None
        Sample mean or proportion (None without observations).
    low, high : float or None
        Interval bounds (None when the interval is undefined, e.g. a mean of
        one observation).
    """

    n: int
    estimate: float | None
    low: float | None
    high: float | None


def t_interval(values: Sequence[float], confidence: float = 0.95) -> Interval:
    """Mean of ``values`` with the Student's t interval ``mean +/- t * sd / sqrt(n)``.

    Parameters
    ----------
    values : sequence of float
        Observations, in their own unit; ``None`` entries are skipped.
    confidence : float
        Two-sided confidence level.

    Returns
    -------
    Interval
        Bounds are None for fewer than two observations.
    """
    x = np.array([v for v in values if v is not None], dtype=float)
    n = int(x.size)
    if n == 0:
        return Interval(0, None, None, None)
    mean = float(np.mean(x))
    if n == 1:
        return Interval(1, mean, None, None)
    half = float(stats.t.ppf(0.5 + 0.5 * confidence, n - 1)) * float(np.std(x, ddof=1)) / math.sqrt(n)
    return Interval(n, mean, mean - half, mean + half)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> Interval:
    """Success rate ``successes / n`` with Wilson's score interval (no continuity correction).

    ``(p + z^2 / 2n +/- z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)``; unlike
    the normal approximation it stays inside [0, 1] and is not empty at 0 or
    ``n`` successes.
    """
    if n == 0:
        return Interval(0, None, None, None)
    if not 0 <= successes <= n:
        raise ValueError(f"successes: expected 0 to {n}, got {successes}")
    p = successes / n
    z = float(stats.norm.ppf(0.5 + 0.5 * confidence))
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return Interval(n, p, max(0.0, centre - half), min(1.0, centre + half))
