"""Memoized pure functions of arrays: the path and speed tables of a scenario, computed once per input.

A sweep builds the same few scenarios over and over (the paper grid: three
paths, two strategies, many seeds), and the spline, the path checks and the
speed profiles of a path are pure functions of its waypoints and a handful of
numbers. :func:`pure_cache` remembers their results for the most recent
distinct inputs. It is a cache of a pure function and holds no other state:

* the key is every argument, arrays by dtype, shape and bytes, numbers by
  type and exact value (``-0.0`` and ``0.0`` differ, so do ``True`` and
  ``1``), tuples and frozen dataclasses (a settings section) by the keys of
  their items, so a result is never returned for a different input;
* the stored arrays are read-only and every call returns fresh copies, so a
  caller that writes into a result cannot change what the next call gets;
* a call that raises stores nothing (the next one raises again), and a call
  with an argument of another kind (a list, say) is computed afresh, unstored.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])


_FIELDS: dict[type, tuple[str, ...]] = {}
"""Field names of each frozen dataclass keyed so far (a class's fields never change)."""


def _key(value: Any) -> Any:
    """The exact key of one argument (see the module docstring); TypeError for a kind without one."""
    kind = type(value)
    if kind is float:
        return (float, value.hex())
    if kind is np.ndarray or isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if kind is str or kind is int or kind is bool or value is None:
        return (kind, value)
    if isinstance(value, np.floating):
        return (kind, float(value).hex())
    if isinstance(value, (bool, int, str, np.integer)):
        return (kind, value)
    if kind is tuple:
        return (tuple, *map(_key, value))
    if isinstance(value, tuple):
        return (kind, *map(_key, value))
    names = _FIELDS.get(kind)
    if names is None:
        if not (dataclasses.is_dataclass(value) and kind.__dataclass_params__.frozen):  # type: ignore[attr-defined]
            raise TypeError(f"pure_cache: cannot key an argument of type {kind.__name__}")
        names = _FIELDS.setdefault(kind, tuple(f.name for f in dataclasses.fields(value)))
    return (kind, tuple(_key(getattr(value, name)) for name in names))


class _Arg:
    """An argument of a memoized call with its exact key; ``value`` is what the function receives."""

    __slots__ = ("key", "value")

    def __init__(self, value: Any) -> None:
        self.key: Any = _key(value)
        self.value: Any = value

    def received(self) -> Any:
        """What the function receives: a read-only copy of an array, the value itself otherwise."""
        if isinstance(self.value, np.ndarray):
            frozen = np.array(self.value, copy=True)
            frozen.setflags(write=False)
            return frozen
        return self.value

    def __hash__(self) -> int:
        return hash(self.key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Arg) and self.key == other.key


def _frozen(result: Any) -> Any:
    """``result`` with every array read-only (arrays, and tuples of arrays or plain values)."""
    if isinstance(result, np.ndarray):
        result.setflags(write=False)
    elif isinstance(result, tuple):
        for item in result:
            _frozen(item)
    return result


def _copied(result: Any) -> Any:
    """A fresh, writable copy of every array in ``result``."""
    if type(result) is tuple:
        return tuple([item.copy() if type(item) is np.ndarray else _copied(item) for item in result])
    if isinstance(result, np.ndarray):
        return result.copy()
    if isinstance(result, tuple):
        return tuple(_copied(item) for item in result)
    return result


def pure_cache(maxsize: int) -> Callable[[F], F]:
    """Memoize a pure function of arrays, numbers, strings, tuples and frozen dataclasses of them.

    Positional arguments only; the results of the last ``maxsize`` distinct
    inputs are kept.

    The function must read nothing but its arguments and return an array, a
    plain value or a tuple of them. See the module docstring for the key and
    the copies. ``wrapped.cache_clear()`` and ``wrapped.cache_info()`` are
    those of :func:`functools.lru_cache`.
    """

    def decorate(function: F) -> F:
        @functools.lru_cache(maxsize=maxsize)
        def stored(*args: _Arg) -> Any:
            return _frozen(function(*(a.received() for a in args)))

        @functools.wraps(function)
        def wrapper(*args: Any) -> Any:
            try:
                keys = [_Arg(a) for a in args]
            except TypeError:  # an argument without an exact key (a list, say): computed afresh
                return function(*args)
            result = _copied(stored(*keys))
            for key in keys:  # a stored key keeps the bytes it compares, not a second copy
                key.value = None
            return result

        wrapper.cache_clear = stored.cache_clear  # type: ignore[attr-defined]
        wrapper.cache_info = stored.cache_info  # type: ignore[attr-defined]
        return wrapper  # type: ignore[return-value]

    return decorate
