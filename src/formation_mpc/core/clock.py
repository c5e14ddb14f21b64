"""A monotonic clock that compiled code can read: the one behind ``time.perf_counter``.

The simulation's compiled loop (:mod:`formation_mpc.sim.run_kernel`) times each
step and each team step itself, so a step's time in the log is what that step
cost, without a return to Python to read a clock. :func:`now_s` reads the C
library's ``clock_gettime(CLOCK_MONOTONIC)``, which is what ``time.perf_counter``
reads on Linux and macOS; :func:`clock_buffer` is the two-word ``timespec`` it
writes into, allocated once by the caller. Without numba (or with the JIT disabled) the
same function runs through ctypes. On a platform without ``clock_gettime`` (Windows)
:func:`clock_available` is False and the simulation steps in Python instead.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import numpy as np

from formation_mpc.core.jit import njit_inline

# CLOCK_MONOTONIC in <time.h>: 1 on Linux, 6 on macOS
_MONOTONIC = 6 if sys.platform == "darwin" else 1


def _libc() -> ctypes.CDLL | None:
    """The C library when it has ``clock_gettime`` (then also visible to compiled code), else None."""
    if sys.platform.startswith("win"):
        return None
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("c"))
        lib.clock_gettime.argtypes = [ctypes.c_int32, ctypes.c_void_p]
        lib.clock_gettime.restype = ctypes.c_int32
    except (OSError, AttributeError, TypeError):
        return None
    return lib


_LIBC = _libc()


def clock_available() -> bool:
    """True when :func:`now_s` can read the monotonic clock on this platform."""
    return _LIBC is not None


def _external():  # noqa: ANN202 - numba's external function or ctypes'
    """``clock_gettime`` as numba links it by name, or the ctypes function when the kernels run as
    Python (no numba, or ``NUMBA_DISABLE_JIT=1``: an external function called from Python only
    builds a signature)."""
    from formation_mpc.core.jit import jit_available

    if not jit_available():
        return None if _LIBC is None else _LIBC.clock_gettime
    from numba import types

    return types.ExternalFunction("clock_gettime", types.int32(types.int32, types.intp))


_clock_gettime = _external()


def clock_buffer() -> np.ndarray:
    """The ``struct timespec`` :func:`now_s` writes into: seconds and nanoseconds, two int64 words."""
    return np.zeros(2, dtype=np.int64)


@njit_inline
def now_s(buffer: np.ndarray) -> float:
    """Seconds on the monotonic clock (s), read into ``buffer`` (:func:`clock_buffer`).

    Only differences mean anything, as with ``time.perf_counter``.
    """
    _clock_gettime(_MONOTONIC, buffer.ctypes.data)
    return float(buffer[0]) + 1e-9 * float(buffer[1])
