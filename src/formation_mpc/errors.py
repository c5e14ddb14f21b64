"""Errors that describe bad input; the CLI turns them into one ``error:`` line."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: a config field, a file, an option.

    The message names where the problem is (field, file and line) and what
    was expected; it is shown as is, without a traceback.
    """


class ConfigError(InputError):
    """A config file, a ``--set`` override or a settings value is invalid."""
