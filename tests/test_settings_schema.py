"""The settings schema: one declaration per field, from which checks, listings and docs follow."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from formation_mpc.errors import ConfigError
from formation_mpc.settings import schema
from formation_mpc.settings.docs import attribute_docs, settings_keys, settings_markdown
from formation_mpc.settings.spec import FieldSpec, spec

DOCS = Path(__file__).resolve().parents[1] / "docs" / "settings.md"


def test_docs_settings_md_is_current() -> None:
    """Regenerate with: python -m formation_mpc.settings.docs docs/settings.md"""
    assert DOCS.read_text(encoding="utf-8") == settings_markdown()


def test_every_key_is_listed_with_a_doc_and_every_spec_field_with_its_range() -> None:
    keys = settings_keys()
    names = {k.key for k in keys}
    for section in dataclasses.fields(schema.Settings):
        for f in dataclasses.fields(typing.get_type_hints(schema.Settings)[section.name]):
            assert f"{section.name}.{f.name}" in names
    for k in keys:
        assert k.doc, f"{k.key} has no entry in its section's Attributes"
    by_key = {k.key: k for k in keys}
    assert by_key["mpc.dt"].accepts == "[0.0001, 1]" and by_key["mpc.dt"].unit == "s"
    assert by_key["strategy.name"].accepts == "single | dual | hybrid"
    assert by_key["weights.q"].accepts == "4 values, each in [0, 1e9]"
    assert by_key["formation.relax_sx"].doc.startswith("Curvature sensitivities")  # a shared entry


def test_the_config_command_lists_the_keys(cli) -> None:
    code, out, err = cli("config")
    assert code == 0, err
    for key in ("mpc.horizon", "safety.filter", "goal.max_time_s"):
        assert key in out
    code, out, _ = cli("config", "--section", "goal")
    assert code == 0
    assert {line.split(" ")[0] for line in out.splitlines() if not line.startswith(" ")} == {
        "goal.tolerance", "goal.stop_speed", "goal.max_time_s",
    }
    assert "accepts (0, 1e6]" in out


def test_ranges_and_choices_come_from_the_spec() -> None:
    meta = FieldSpec(unit="m", lo=0, lo_open=True, hi=2)
    assert meta.range_text() == "(0, 2]"
    assert meta.problem(2.0) is None and meta.problem(0.0) == "a value in (0, 2] m"
    assert FieldSpec(choices=("a", "b")).problem("c") == "one of a, b"
    assert FieldSpec(lo=0).problem((1.0, -1.0)) == "values in [0, inf)"
    with pytest.raises(ConfigError, match=r"^strategy\.peer_coupling: expected one of paper, full"):
        schema.resolve_settings(None, None, ["strategy.peer_coupling=fulll"])


def test_a_plain_field_keeps_working_beside_spec_fields() -> None:
    """A field declared the old way (plain default) has no spec: only its ``need`` lines check it."""

    @dataclasses.dataclass(frozen=True)
    class Section:
        """A section.

        Attributes
        ----------
        plain : float
            Declared the old way (m).
        declared : int
            Declared with its spec.
        """

        plain: float = 0.5
        declared: int = spec(3, lo=1, hi=5)

    docs = attribute_docs(Section)
    assert docs == {"plain": "Declared the old way (m).", "declared": "Declared with its spec."}
    specs = {f.name: f.metadata.get("spec") for f in dataclasses.fields(Section)}
    assert specs["plain"] is None and specs["declared"].problem(9) == "a value in [1, 5]"
    assert Section().declared == 3 and Section(plain=-1.0).plain == -1.0


def test_settings_of_a_strategy_and_overrides_are_resolved_once_and_errors_raised_every_time() -> None:
    from formation_mpc.errors import InputError
    from formation_mpc.settings.schema import CommandLineOverrides, resolve_settings

    first = resolve_settings("dual", None, ["mpc.horizon=7"])
    assert resolve_settings("dual", None, ("mpc.horizon=7",)) is first and first.mpc.horizon == 7
    assert resolve_settings("dual", None, ["mpc.horizon=8"]).mpc.horizon == 8
    assert resolve_settings("single").strategy.name == "single"
    for _ in range(2):
        with pytest.raises(InputError, match=r"^--set mpc\.horizon: "):
            resolve_settings("dual", None, CommandLineOverrides(["mpc.horizon=0"]))
        with pytest.raises(InputError, match=r"^mpc\.horizon: "):
            resolve_settings("dual", None, ["mpc.horizon=0"])
