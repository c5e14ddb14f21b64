"""Where each cost term's rows sit in a robot's state terms: the layout, declared once.

A robot's :class:`~formation_mpc.qp.problem.StateTerms` hold, per stage, the
blocks of :func:`term_blocks` that its settings switch on (the built-in
tracking, lateral and velocity blocks, then the registered stage terms of
:mod:`formation_mpc.control.terms`), in this order, then
:data:`COUPLING_ROWS` rows per formation coupling. The readable builder
(:func:`formation_mpc.control.fidelity_terms.readable_robot_terms`) stacks the
term functions of :mod:`formation_mpc.control.costs` in this order; the
compiled builder (:mod:`formation_mpc.control.terms_kernel`) reads each block's
first row from :func:`offsets` (packed with the settings once per run), so no
offset is kept by hand. ``docs/extending.md`` walks through adding a term.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from formation_mpc.control import terms
from formation_mpc.settings.schema import Settings


def _always(_settings: Settings) -> bool:
    return True


@dataclass(frozen=True)
class TermBlock:
    """One block of rows per stage of a robot's own cost.

    Attributes
    ----------
    name : str
        The block's name (the key of :func:`offsets`).
    rows : int
        Rows per stage.
    weight : str
        The settings field(s) that weigh it (documentation and ``docs/extending.md``).
    enabled : callable
        ``enabled(settings)``: whether a run with these settings has the block
        (a block that is off takes no rows).
    """

    name: str
    rows: int
    weight: str
    enabled: Callable[[Settings], bool] = _always


BUILT_IN_BLOCKS: tuple[TermBlock, ...] = (
    TermBlock("tracking", 4, "weights.q, weights.qf"),  # x, y, theta, v against the reference (eq. 8)
    TermBlock("lateral", 1, "weights.lateral"),  # cross-track error
    TermBlock("velocity", 1, "weights.velocity (weights.matching when speed_adjust = matching)"),
)
"""The blocks every robot has, written by the term builders themselves."""


def term_blocks() -> tuple[TermBlock, ...]:
    """The robot's own blocks, in row order: the built-in ones, then the registered stage terms
    (:data:`formation_mpc.control.terms.STAGE_TERMS`)."""
    return _blocks_of(terms.STAGE_TERMS)


@cache
def _blocks_of(stage_terms: tuple) -> tuple[TermBlock, ...]:
    """:func:`term_blocks` for this tuple of stage terms (built once per tuple)."""
    return BUILT_IN_BLOCKS + tuple(
        TermBlock(t.name, t.rows, f"control/terms/{t.name}.py", t.enabled) for t in stage_terms
    )


COUPLING_ROWS = 3
"""Rows per formation coupling (x, y, theta), after the own blocks, one group per coupling."""


def offsets(settings: Settings | None = None) -> dict[str, int]:
    """First row of each block the settings switch on (default settings when None), and ``"formation"``.

    ``"formation"`` is the first coupling's first row (the number of own rows).
    A block that is off has no key.
    """
    settings = Settings() if settings is None else settings
    out: dict[str, int] = {}
    row = 0
    for block in term_blocks():
        if block.enabled(settings):
            out[block.name] = row
            row += block.rows
    out["formation"] = row
    return out


OFFSETS = offsets()
OWN_ROWS = OFFSETS["formation"]
"""Own rows per stage with the default settings."""


def term_rows(couplings: int, settings: Settings | None = None) -> int:
    """Rows per stage of a robot with ``couplings`` formation couplings (default settings when None)."""
    own = OWN_ROWS if settings is None else offsets(settings)["formation"]
    return own + COUPLING_ROWS * couplings
