"""Optional compilation of the numeric kernels with numba.

:func:`njit` compiles a function with numba (cached on disk) when numba is
installed and returns it unchanged otherwise, so every kernel stays plain,
runnable Python. Modules holding kernels are imported only when a fast path is
chosen, so importing the package or starting the CLI never imports numba.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.util import find_spec
from typing import TypeVar

F = TypeVar("F", bound=Callable)


def jit_available() -> bool:
    """True when numba is installed and imports, so the kernels run compiled."""
    if find_spec("numba") is None:
        return False
    try:
        import numba  # noqa: F401
    except ImportError:  # installed but unusable (e.g. built for another numpy)
        return False
    return True


def njit(function: F) -> F:
    """``function`` compiled by ``numba.njit(cache=True)``, or ``function`` itself without numba.

    The compiled kernel is bit-for-bit the same algorithm: no ``fastmath``,
    so results agree with the interpreted function to rounding.
    """
    try:
        import numba
    except ImportError:
        return function
    return numba.njit(cache=True, nogil=True)(function)
