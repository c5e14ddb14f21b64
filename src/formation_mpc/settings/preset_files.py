"""Reading the shipped preset files (``settings/presets/*.toml``); see :mod:`~formation_mpc.settings.presets`.

This module imports nothing of the settings schema, so that
:func:`formation_mpc.settings.schema.resolve_settings` can read a preset.
"""

from __future__ import annotations

import difflib
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from formation_mpc.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class Preset:
    """One preset file.

    Attributes
    ----------
    name : str
        The file's stem, e.g. ``"paper-scripts-single"``.
    description : str
        One line from its ``[preset]`` table.
    strategy : str or None
        The strategy its settings are for (None for a group).
    members : tuple of str
        A group's member presets (empty for a plain preset).
    data : dict
        Its settings sections (``{section: {field: value}}``).
    file : Path
        Where it is.
    """

    name: str
    description: str
    strategy: str | None
    members: tuple[str, ...]
    data: dict[str, Any]
    file: Path


def preset_dir() -> Path:
    """The folder of the shipped preset files."""
    return Path(str(resources.files("formation_mpc.settings") / "presets"))


def preset_names() -> list[str]:
    """Names of every shipped preset, sorted."""
    return sorted(p.stem for p in preset_dir().glob("*.toml"))


def load_preset(name: str) -> Preset:
    """Read and check preset ``name``.

    Raises
    ------
    ConfigError
        For an unknown name (with the nearest one) or a malformed file.
    """
    names = preset_names()
    if name not in names:
        close = difflib.get_close_matches(str(name), names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else f" (presets: {', '.join(names)})"
        raise ConfigError(f"--preset: unknown preset {name!r}{hint}")
    file = preset_dir() / f"{name}.toml"
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{file}: unreadable preset: {exc}") from None
    meta = data.pop("preset", None)
    if not isinstance(meta, dict) or not isinstance(meta.get("description"), str):
        raise ConfigError(f"{file}: expected a [preset] table with a description")
    members = tuple(meta.get("members", ()))
    if members:
        if data:
            raise ConfigError(f"{file}: a group preset lists members and no settings")
        for member in members:
            if load_preset(member).members:
                raise ConfigError(f"{file}: member {member!r} is itself a group")
        return Preset(name, meta["description"], None, members, {}, file)
    section = data.get("strategy", {})
    strategy = section.get("name") if isinstance(section, dict) else None
    if not isinstance(strategy, str):
        raise ConfigError(f"{file}: expected [strategy] name (the schema checks which)")
    return Preset(name, meta["description"], strategy, (), data, file)


def expand(name: str) -> list[Preset]:
    """The plain presets that ``name`` stands for: itself, or a group's members."""
    preset = load_preset(name)
    return [load_preset(m) for m in preset.members] if preset.members else [preset]


def preset_for(name: str, strategy: str | None) -> Preset:
    """The plain preset of ``name`` for ``strategy`` (a group's member of that strategy).

    Raises
    ------
    ConfigError
        When the preset has no member for ``strategy``.
    """
    members = expand(name)
    if strategy is None:
        return members[0]
    for p in members:
        if p.strategy == strategy:
            return p
    have = ", ".join(str(p.strategy) for p in members)
    raise ConfigError(f"--preset {name}: no settings for strategy {strategy!r} (it has: {have})")
