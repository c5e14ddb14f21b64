"""Settings: the one schema of every tunable, TOML files and ``--set`` overrides."""

from formation_mpc.settings.schema import Settings, paper_config, resolve_settings, to_toml

__all__ = ["Settings", "paper_config", "resolve_settings", "to_toml"]
