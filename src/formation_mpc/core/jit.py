"""Optional compilation of the numeric kernels with numba.

:func:`njit` compiles a function with numba (cached on disk) when numba is
installed and returns it unchanged otherwise, so every kernel stays plain,
runnable Python. Modules holding kernels are imported only when a fast path is
chosen, so importing the package or starting the CLI never imports numba.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import cache
from importlib.util import find_spec
from pathlib import Path
from typing import TypeVar

F = TypeVar("F", bound=Callable)


def jit_available() -> bool:
    """True when numba is installed, imports and compiles, so the kernels run compiled.

    False with numba's JIT turned off (``NUMBA_DISABLE_JIT=1``): numba then
    hands every decorated function back as it is, and the kernels run as Python.
    """
    if find_spec("numba") is None:
        return False
    try:
        import numba
    except ImportError:  # installed but unusable (e.g. built for another numpy)
        return False
    return not numba.config.DISABLE_JIT


def njit(function: F) -> F:
    """``function`` compiled by ``numba.njit(cache=True)``, or ``function`` itself without numba.

    The compiled kernel is bit-for-bit the same algorithm: no ``fastmath``,
    so results agree with the interpreted function to rounding.
    """
    try:
        import numba
    except ImportError:
        return function
    _prepare_numba()
    return numba.njit(cache=True, nogil=True, pipeline_class=_kernel_compiler())(function)


PACKAGE = Path(__file__).resolve().parents[1]
STAMP = "kernel_sources.stamp"


def kernel_sources_digest(root: Path) -> str:
    """A digest of every ``.py`` file below ``root`` that compiles a kernel (name, size, mtime)."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        try:
            if "@njit" not in path.read_text(encoding="utf-8", errors="replace"):
                continue
            st = path.stat()
        except OSError:
            continue
        digest.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns};".encode())
    return digest.hexdigest()


def clear_stale_caches(root: Path) -> bool:
    """Delete the kernel caches below ``root`` when a kernel source changed since they were written.

    numba keys a cached kernel on its own source file only, so a kernel that
    calls one of another file keeps stale machine code when only that other
    file changes (an edit in a development checkout). The digest of every
    kernel source is kept in ``root/core/__pycache__/kernel_sources.stamp``;
    when it differs, every ``*.nbi`` / ``*.nbc`` below ``root`` goes and the
    kernels compile afresh. Returns True when caches were cleared. A folder
    that cannot be written (an installed package read-only to its user) is
    left as it is: numba then caches elsewhere, by file, as before.
    """
    stamp = root / "core" / "__pycache__" / STAMP
    digest = kernel_sources_digest(root)
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(digest)  # first: a folder that cannot be written keeps its caches
    except OSError:
        return False
    for cached in [*root.rglob("*.nbi"), *root.rglob("*.nbc")]:
        try:
            cached.unlink(missing_ok=True)
        except OSError:
            continue
    return True


FIRST_CLASS_NOTICE = r".*First-class function type feature is experimental"
"""The message of numba's notice that first-class function types are experimental (a regular
expression; numba may wrap the text in terminal highlighting, hence the leading ``.*``)."""


@cache
def _prepare_numba() -> bool:
    """Once per process, before the first kernel is compiled: :func:`clear_stale_caches`
    on this package (its result returned)."""
    return clear_stale_caches(PACKAGE)


@contextmanager
def _without_first_class_notice() -> Iterator[None]:
    """numba's notice that first-class function types are experimental ignored in this block.

    The term builder calls the registered terms' writers through them
    (:mod:`formation_mpc.control.terms_kernel`); the notice says nothing a user
    can act on. It is issued while a kernel compiles, which is often inside a
    caller's ``warnings.catch_warnings()`` (every pytest test runs in one) that
    drops any filter set when the package was imported, so the filter is set
    around each compilation instead. Every other warning passes as before.
    """
    import warnings

    from numba.core.errors import NumbaExperimentalFeatureWarning

    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message=FIRST_CLASS_NOTICE, category=NumbaExperimentalFeatureWarning
        )
        yield


@cache
def _kernel_compiler() -> type:
    """numba's compiler (``numba.core.compiler.Compiler``, as ``pipeline_class``), compiling
    under :func:`_without_first_class_notice`; the same passes, so the same machine code and caches."""
    from numba.core.compiler import Compiler

    class KernelCompiler(Compiler):
        def compile_extra(self, func):  # noqa: ANN001, ANN202 - numba's signature
            with _without_first_class_notice():
                return super().compile_extra(func)

        def compile_ir(self, func_ir, lifted=(), lifted_from=None):  # noqa: ANN001, ANN202
            with _without_first_class_notice():
                return super().compile_ir(func_ir, lifted, lifted_from)

    return KernelCompiler


def njit_inline(function: F) -> F:
    """:func:`njit`, with every call inlined into its compiled caller (numba's ``inline="always"``).

    For the small helpers a hot kernel calls in its loops: inlined, the
    caller holds its arrays once instead of taking a reference to every
    array argument at every call (atomic reference counting, a few
    nanoseconds each, which added up to a quarter of a control step).
    Without numba: ``function`` itself.
    """
    try:
        import numba
    except ImportError:
        return function
    _prepare_numba()
    return numba.njit(cache=True, nogil=True, inline="always", pipeline_class=_kernel_compiler())(function)


def borrowing_supported() -> bool:
    """Whether this numba takes the ``_nrt`` option :func:`njit_borrowing` relies on."""
    try:
        from numba.core.options import DefaultOptions
    except ImportError:
        return False
    return hasattr(DefaultOptions, "_nrt")


def njit_borrowing(function: F) -> F:
    """:func:`njit` without numba's reference counting (``_nrt=False``), for kernels that allocate nothing.

    Such a kernel only borrows the arrays its caller holds for the length of
    the call, so counting references to them (an atomic operation per array
    and per use, about a tenth of a control step) buys nothing. A kernel that
    allocates an array does not compile this way (numba refuses it), so the
    promise is checked when it compiles. ``_nrt`` is an undocumented numba
    option (present from 0.59 to at least 0.68): a numba without it gets the
    plain :func:`njit`, the same results at the old speed. Without numba:
    ``function`` itself.
    """
    try:
        import numba
    except ImportError:
        return function
    _prepare_numba()
    if not borrowing_supported():  # an undocumented option: a numba without it counts references
        return numba.njit(cache=True, nogil=True, pipeline_class=_kernel_compiler())(function)
    return numba.njit(cache=True, nogil=True, _nrt=False, pipeline_class=_kernel_compiler())(function)
