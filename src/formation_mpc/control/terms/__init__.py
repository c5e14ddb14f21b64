"""The registered stage terms: cost rows on one stage's predicted state, one module each.

A stage term is a block of rows per stage that depends on the robot's
reference states and the path heading at its reference samples (for example
the scripts' heading row, :mod:`formation_mpc.control.terms.heading`). Its
module declares it as a :class:`StageTerm`: its name, rows per stage, the
setting that weighs it and when it is on, its readable numpy rows (the oracle)
and its compiled row writer. Registering it is one line in :data:`STAGE_TERMS`;
the layout (:mod:`formation_mpc.control.layout`) gives it rows after the
velocity row, the readable builder stacks its readable rows there and the
compiled builder (:mod:`formation_mpc.control.terms_kernel`) calls its writer.
``docs/extending.md`` walks through adding one.
"""

from __future__ import annotations

from formation_mpc.control.terms import heading
from formation_mpc.control.terms.base import StageTerm
from formation_mpc.settings.schema import Settings

STAGE_TERMS: tuple[StageTerm, ...] = (
    heading.TERM,
)
"""Every registered stage term, in row order."""


def enabled_terms(settings: Settings) -> tuple[StageTerm, ...]:
    """The registered terms these settings switch on, in row order."""
    return tuple(t for t in STAGE_TERMS if t.enabled(settings))
