"""Every settings key with its type, default, unit, range and doc, from the one schema.

The type and default are the dataclass field's, unit, range and choices its
:func:`~formation_mpc.settings.spec.spec`, the doc its entry in the section's
numpydoc ``Attributes`` block. ``formation-mpc config`` prints them;
``docs/settings.md`` is generated from them::

    python -m formation_mpc.settings.docs docs/settings.md
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import sys
import typing
from dataclasses import dataclass
from pathlib import Path

from formation_mpc.errors import ConfigError, did_you_mean
from formation_mpc.settings.schema import Settings


@dataclass(frozen=True)
class KeyDoc:
    """One settings key.

    Attributes
    ----------
    key : str
        ``section.field``.
    kind : str
        Type as written in the schema (``float``, ``int``, ``str``, ``bool``, ``tuple[float, ...]``).
    default : object
        Default value (the single leader's Table I column).
    unit : str
        Unit, empty for none.
    accepts : str
        Range (an interval), choices, or vector length; empty when only the
        cross-field checks of ``validate`` apply.
    doc : str
        The Attributes entry, on one line.
    """

    key: str
    kind: str
    default: object
    unit: str
    accepts: str
    doc: str


def attribute_docs(cls: type) -> dict[str, str]:
    """``{field: doc}`` from the numpydoc ``Attributes`` block of ``cls`` (an entry may name several)."""
    text = inspect.getdoc(cls) or ""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes") + 2
    except StopIteration:
        return {}
    docs: dict[str, str] = {}
    names: list[str] = []
    body: list[str] = []

    def flush() -> None:
        for name in names:
            docs[name] = " ".join(" ".join(body).split())

    for line in lines[start:]:
        if line and not line.startswith(" "):
            if re.match(r"^[-=]{3,}$", line.strip()):  # the next section's underline
                break
            flush()
            names = [n.strip() for n in line.split(":", 1)[0].split(",")]
            body = []
        elif line.strip():
            body.append(line.strip())
    flush()
    return docs


def _kind(hint: object) -> str:
    return hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")


def settings_keys(section: str | None = None) -> list[KeyDoc]:
    """Every key of the schema (of one ``section``), in declaration order.

    Raises
    ------
    ConfigError
        For an unknown section.
    """
    sections = [f.name for f in dataclasses.fields(Settings)]
    if section is not None and section not in sections:
        hint = did_you_mean(section, sections)
        raise ConfigError(
            f"--section: unknown section {section!r}; expected one of {', '.join(sections)}{hint}"
        )
    out = []
    hints_of = typing.get_type_hints(Settings)
    for name in sections if section is None else [section]:
        cls = hints_of[name]
        docs = attribute_docs(cls)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            meta = f.metadata.get("spec")
            unit = meta.unit if meta is not None else ""
            accepts = ""
            if meta is not None:
                if meta.choices:
                    accepts = " | ".join(meta.choices)
                else:
                    accepts = meta.range_text()
                if meta.length:
                    accepts = f"{meta.length} values" + (f", each in {accepts}" if accepts else "")
            out.append(KeyDoc(f"{name}.{f.name}", _kind(hints[f.name]), f.default, unit, accepts,
                              docs.get(f.name, "")))
    return out


def _show(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def settings_text(section: str | None = None) -> str:
    """The keys as plain text, one block per key, for ``formation-mpc config``."""
    blocks = []
    for k in settings_keys(section):
        parts = [f"default {_show(k.default)}"]
        if k.unit:
            parts.append(f"unit {k.unit}")
        if k.accepts:
            parts.append(f"accepts {k.accepts}")
        blocks.append(f"{k.key} ({k.kind}): {'; '.join(parts)}\n    {k.doc}")
    return "\n".join(blocks) + "\n"


def settings_markdown() -> str:
    """``docs/settings.md``: one table per section."""
    lines = [
        "# Settings",
        "",
        "Generated from the schema (`src/formation_mpc/settings/schema.py`) by",
        "`python -m formation_mpc.settings.docs docs/settings.md`; do not edit by hand.",
        "Every key is set in a TOML file (`[section]` then `field = value`) or with",
        "`--set section.field=value`; `formation-mpc config` prints the same list.",
        "Defaults are the single leader's Table I column; the dual and hybrid strategies",
        "start from the dual column (`weights.q`, `weights.qf` 1000, 1000, 20, 1;",
        "`weights.formation_x` 8000; `weights.formation_theta` 1000).",
        "",
    ]
    current = None
    for k in settings_keys():
        section = k.key.split(".")[0]
        if section != current:
            current = section
            lines += [f"## [{section}]", "", "| key | type | default | unit | accepts | description |",
                      "|---|---|---|---|---|---|"]
        doc = k.doc.replace("|", "\\|")
        accepts = k.accepts.replace("|", "\\|")
        lines.append(f"| `{k.key}` | {k.kind} | `{_show(k.default)}` | {k.unit} | {accepts} | {doc} |")
    out = []
    for i, line in enumerate(lines):  # a blank line before each new section heading
        if line.startswith("## [") and i and lines[i - 1] != "":
            out.append("")
        out.append(line)
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> None:
    """Write ``docs/settings.md`` (or the file named by the first argument)."""
    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0] if args else "docs/settings.md")
    target.write_text(settings_markdown(), encoding="utf-8")
    print(f"wrote {target}")


if __name__ == "__main__":  # pragma: no cover
    main()
