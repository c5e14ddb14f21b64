"""Where each cost term's rows sit in a robot's state terms: the layout, declared once.

A robot's :class:`~formation_mpc.qp.problem.StateTerms` hold, per stage, the
blocks below in this order; the readable builder
(:meth:`formation_mpc.control.team.TeamPlanner.robot_terms_reference`) stacks
the term functions of :mod:`formation_mpc.control.costs` in this order and the
compiled builder (:mod:`formation_mpc.core.terms_kernel`) writes them at these
offsets. Adding a term: its readable function in ``control/costs.py`` and its
rows in the compiled builder, and one entry here.
"""

from __future__ import annotations

TERM_BLOCKS: tuple[tuple[str, int], ...] = (
    ("tracking", 4),  # x, y, theta, v against the reference: Q (Qf at the last stage)
    ("lateral", 1),  # cross-track error
    ("velocity", 1),  # speed against the reference speed
)
"""The robot's own blocks: name and rows per stage."""
COUPLING_ROWS = 3
"""Rows per formation coupling (x, y, theta), after the own blocks, one group per coupling."""


def offsets() -> dict[str, int]:
    """First row of each own block, and ``"formation"``: the first coupling's first row."""
    out: dict[str, int] = {}
    row = 0
    for name, size in TERM_BLOCKS:
        out[name] = row
        row += size
    out["formation"] = row
    return out


OFFSETS = offsets()
OWN_ROWS = OFFSETS["formation"]
TRACKING, LATERAL, VELOCITY = OFFSETS["tracking"], OFFSETS["lateral"], OFFSETS["velocity"]
FORMATION = OFFSETS["formation"]


def term_rows(couplings: int) -> int:
    """Rows per stage of a robot with ``couplings`` formation couplings."""
    return OWN_ROWS + COUPLING_ROWS * couplings
