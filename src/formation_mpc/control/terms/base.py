"""What a stage term declares: :class:`StageTerm` (see :mod:`formation_mpc.control.terms`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from formation_mpc.qp.problem import StateTerms
from formation_mpc.settings.schema import Settings


@dataclass(frozen=True)
class StageTerm:
    """One registered stage term.

    Attributes
    ----------
    name : str
        The block's name in the layout.
    rows : int
        Rows per stage.
    weight : callable
        ``weight(settings)``: the rows' weight.
    enabled : callable
        ``enabled(settings)``: whether a run has the rows (a term that is off takes none).
    readable : callable
        ``readable(reference (T, 4), path_yaw (T,), weight) -> StateTerms``: the
        rows in numpy, the definition the compiled writer is tested against.
    write : callable
        ``write(k, reference (T, 4), path_yaw (T,), weight, r, rows, targets, weights)``:
        stage ``k``'s rows into ``rows[k, r:r + rows]`` (T, m, 4), ``targets`` and
        ``weights`` (T, m), in numba-compatible Python (it is compiled with the
        term builder); ``rows`` starts zeroed.
    """

    name: str
    rows: int
    weight: Callable[[Settings], float]
    enabled: Callable[[Settings], bool]
    readable: Callable[[np.ndarray, np.ndarray, float], StateTerms]
    write: Callable[..., None]
