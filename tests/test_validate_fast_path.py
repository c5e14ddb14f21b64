"""``validate`` passes plain values by a shortcut: it must judge them as the full check does."""

from __future__ import annotations

import dataclasses
import math

import pytest

from formation_mpc.settings import schema
from formation_mpc.settings.schema import Settings, paper_config, validate
from formation_mpc.settings.spec import section_specs


def full_checks(cls: type) -> tuple:
    """Every field through ``_coerce`` and its spec's ``problem``: the check without the shortcut."""
    return tuple((key, None, meta) for key, meta in section_specs(cls).items())


def outcome(settings: Settings) -> str:
    try:
        validate(settings)
    except Exception as exc:  # noqa: BLE001 - the type and message are what is compared
        return f"{type(exc).__name__}: {exc}"
    return "ok"


def variants(value: object) -> list[object]:
    """Values of other types and sizes to put in a field that holds ``value``."""
    out: list[object] = [
        True, False, None, "x", 0, -1, 1, 10**9, 10**9 + 1, -(10**10), 0.0, -0.0, 0.5, -1.5,
        1e12, 1.0000001e12, math.inf, -math.inf, math.nan, 3, 2.0, 1e-300, 2**63,
    ]
    if isinstance(value, tuple):
        out += [value[:-1], tuple(math.nan for _ in value), tuple(True for _ in value), list(value),
                tuple(-1.0 for _ in value), tuple(1 for _ in value), (*value, 1.0),
                tuple(2e12 for _ in value)]
    if isinstance(value, str):
        out += [value + "x", value.upper(), ""]
    return out


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_each_field_with_each_kind_of_value_is_judged_as_the_full_check_does(
    strategy: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = paper_config(strategy)
    cases = []
    for section in dataclasses.fields(Settings):
        values = getattr(base, section.name)
        for f in dataclasses.fields(values):
            for value in [getattr(values, f.name), *variants(getattr(values, f.name))]:
                changed = dataclasses.replace(values, **{f.name: value})
                cases.append(dataclasses.replace(base, **{section.name: changed}))
    fast = [outcome(s) for s in cases]
    with monkeypatch.context() as patch:
        patch.setattr(schema, "_field_checks", full_checks)
        full = [outcome(s) for s in cases]
    assert fast == full
    assert fast.count("ok") > 100 and len(set(fast)) > 200
