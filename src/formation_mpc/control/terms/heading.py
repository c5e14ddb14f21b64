"""The authors' scripts' heading row ``w (theta_k - theta_ref_k)^2`` (``weights.heading``, 1/rad^2).

Both scripts' ``linear_mpc_control``: ``cost += 1000.0 * cvxpy.square(x[2, t]
- xref[2, t])``, on top of ``Q``'s yaw weight. Readable rows:
:func:`formation_mpc.control.costs.heading_terms`.
"""

from __future__ import annotations

import numpy as np

from formation_mpc.control.costs import heading_terms
from formation_mpc.control.terms.base import StageTerm
from formation_mpc.qp.problem import StateTerms


def readable(reference: np.ndarray, path_yaw: np.ndarray, weight: float) -> StateTerms:
    """The heading rows of the horizon (numpy): the reference heading (rad) weighted by ``weight``."""
    return heading_terms(reference[:, 2], weight)


def write(k: int, reference: np.ndarray, path_yaw: np.ndarray, weight: float, r: int,
          rows: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> None:
    """Stage ``k``'s heading row at row ``r`` (compiled with the term builder)."""
    rows[k, r, 2] = 1.0
    targets[k, r] = reference[k, 2]
    weights[k, r] = weight


TERM = StageTerm(
    name="heading", rows=1,
    weight=lambda s: s.weights.heading, enabled=lambda s: s.weights.heading > 0,
    readable=readable, write=write,
)
