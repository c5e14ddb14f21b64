"""One declaration per setting: its unit, range, choices and vector length beside its default.

A settings field declared with :func:`spec` carries a :class:`FieldSpec` in its
dataclass metadata. Everything that needs to know about the field reads it
from there: type checks and choices when a value is read
(:func:`formation_mpc.settings.schema.apply_overrides`), the range check in
:func:`formation_mpc.settings.schema.validate`, the ``formation-mpc config``
listing and the generated ``docs/settings.md`` table
(:mod:`formation_mpc.settings.docs`). The field's type is its annotation and
its doc is its entry in the section's numpydoc ``Attributes`` block.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

PLAIN_DECIMAL = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?", re.ASCII)
"""A number as every text input must write it: ASCII digits, one point, an exponent (``fullmatch``)."""


@dataclass(frozen=True)
class FieldSpec:
    """What a settings field accepts, besides its type.

    Attributes
    ----------
    unit : str
        Unit of the value (``"m"``, ``"s"``, ``"rad/s"``, ...); empty for none.
    lo, hi : float or None
        Lowest and highest accepted value (each element of a vector); None for
        no bound of that side.
    lo_open, hi_open : bool
        The bound itself is excluded.
    choices : tuple of str or None
        The accepted strings.
    length : int or None
        Number of elements of a vector field.
    """

    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    length: int | None = None

    def range_text(self) -> str:
        """The accepted range as an interval, e.g. ``(0, 1]``; empty when unbounded."""
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else _number(self.lo)
        hi = "inf" if self.hi is None else _number(self.hi)
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        return f"{left}{lo}, {hi}{right}"

    def admits(self, value: float) -> bool:
        """Whether the number ``value`` lies in the range."""
        if not math.isfinite(value):
            return False
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            return False
        return not (self.hi is not None and (value > self.hi or (self.hi_open and value == self.hi)))

    def problem(self, value: Any) -> str | None:
        """What is wrong with a value of the right type (``expected ...``), or None."""
        if self.choices is not None and value not in self.choices:
            return f"one of {', '.join(self.choices)}"
        numbers = value if isinstance(value, tuple) else (value,)
        if isinstance(value, (bool, str)):
            return None
        if not all(self.admits(float(v)) for v in numbers):
            what = "values" if isinstance(value, tuple) else "a value"
            unit = f" {self.unit}" if self.unit else ""
            return f"{what} in {self.range_text()}{unit}"
        return None


def _number(value: float) -> str:
    """``value`` short: ``0.001``, ``200``, ``1e9``."""
    return f"{value:g}".replace("e+0", "e").replace("e+", "e")


def spec(
    default: Any,
    *,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] | None = None,
    length: int | None = None,
) -> Any:
    """A dataclass field with ``default`` and its :class:`FieldSpec` (see the module docstring).

    Example: ``horizon: int = spec(5, lo=1, hi=200)``.
    """
    meta = FieldSpec(unit, lo, hi, lo_open, hi_open, choices, length)
    return dataclasses.field(default=default, metadata={"spec": meta})


def field_spec(cls: type, name: str) -> FieldSpec | None:
    """The :class:`FieldSpec` of field ``name`` of settings section ``cls``, None if declared plainly."""
    return section_specs(cls).get(name)


@functools.cache
def section_specs(cls: type) -> MappingProxyType[str, FieldSpec | None]:
    """Each field of settings section ``cls`` and its :class:`FieldSpec` (None if declared plainly), in order.

    Read once per class (a cache of a pure function of the class's declaration).
    """
    return MappingProxyType({f.name: f.metadata.get("spec") for f in dataclasses.fields(cls)})
