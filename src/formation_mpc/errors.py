"""Errors that describe bad input; the CLI turns them into one ``error:`` line."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: a config field, a file, an option.

    The message names where the problem is (field, file and line) and what
    was expected; it is shown as is, without a traceback.
    """


class ConfigError(InputError):
    """A config file, a ``--set`` override or a settings value is invalid."""


def did_you_mean(word: str, options: list[str] | tuple[str, ...]) -> str:
    """`` (did you mean 'x'?)`` for the option nearest ``word``, or an empty string if none is near."""
    import difflib

    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
