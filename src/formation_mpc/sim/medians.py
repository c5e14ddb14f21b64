"""The median of a run's timing samples, the value ``np.median`` gives, in a third of its calls.

``np.median`` of a float array partitions it at the middle one or two
places (and at the end, to find a NaN), then takes the mean of the middle:
for an even count ``(a + b) / 2``, which is what ``np.mean`` of the two
computes. :func:`median` does the same partition and arithmetic without
``np.median``'s generic axis handling, which is most of its time on the few
thousand samples of a run.
"""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray) -> float:
    """``float(np.median(values))`` of a non-empty float array of any shape, bit for bit (NaN if any is)."""
    flat = np.ravel(values)
    n = flat.size
    middle = n // 2
    if n % 2:
        part = np.partition(flat, [middle, n - 1])
        centre = part[middle]
    else:
        part = np.partition(flat, [middle - 1, middle, n - 1])
        centre = (part[middle - 1] + part[middle]) / 2.0
    return float("nan") if np.isnan(part[-1]) else float(centre)
