"""Named, shipped configurations: TOML files in ``formation_mpc/settings/presets/``.

A preset file holds a ``[preset]`` table and settings sections, read as a
config file over the Table I column of the preset's strategy
(``[strategy] name``). Its ``[preset]`` table has a one-line ``description``;
a group preset lists ``members`` (other presets, one per strategy) and no
settings. Adding a preset is dropping a file into the folder.

Example
-------
>>> from formation_mpc.settings.presets import preset_settings
>>> preset_settings("paper-scripts", "dual").speed.leader_floor   # doctest: +SKIP
2.5
"""

from __future__ import annotations

from formation_mpc.settings.preset_files import (
    Preset,
    expand,
    load_preset,
    preset_dir,
    preset_for,
    preset_names,
)
from formation_mpc.settings.schema import Settings, resolve_settings

__all__ = [
    "Preset", "expand", "load_preset", "preset_dir", "preset_for", "preset_names", "preset_settings",
    "preset_strategies", "presets_listing",
]


def preset_strategies(name: str) -> list[str]:
    """The strategies of preset ``name`` (a group's, in its order)."""
    return [p.strategy for p in expand(name) if p.strategy is not None]


def preset_settings(name: str, strategy: str | None = None) -> Settings:
    """Settings of preset ``name`` for ``strategy``: its Table I column with the file's sections over it."""
    return resolve_settings(strategy, preset=name)


def presets_listing() -> str:
    """One line per preset: name, strategies, description."""
    lines = []
    for name in preset_names():
        p = load_preset(name)
        what = ", ".join(preset_strategies(name))
        lines.append(f"{name:22s} {what:13s} {p.description}")
    return "\n".join(lines)
