"""numba's notice that first-class function types are experimental stays off the user's terminal.

The term builder calls the registered terms' writers through a tuple of compiled
functions, and numba issues the notice when such a kernel compiles. A filter set
when the package is imported does not hold there: the caller's
``warnings.catch_warnings()`` blocks (pytest runs every test in one) drop it. The
package's kernels compile with the notice ignored instead; every other warning passes,
numba's own included.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("numba")

SCRIPT = textwrap.dedent(
    """
    import json
    import warnings

    import numba
    from numba import literal_unroll

    with warnings.catch_warnings():  # a caller's block around the import drops filters set in it
        from formation_mpc.core.jit import njit, njit_borrowing, njit_inline


    def plus_one(x):
        return x + 1.0


    def twice(x):
        return 2.0 * x


    def total_of(values):
        total = 0.0
        for v in values:
            total += v
        return total


    WRITERS = (njit(plus_one), njit(twice))
    PLAIN_WRITERS = (numba.njit(plus_one), numba.njit(twice))


    def through_writers(x):
        total = 0.0
        for write in literal_unroll(WRITERS):
            total += write(x)
        return total


    def through_plain_writers(x):
        total = 0.0
        for write in literal_unroll(PLAIN_WRITERS):
            total += write(x)
        return total


    def seen(kernel, argument=1.5):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = kernel(argument)
        return value, [f"{w.category.__name__}: {w.message}" for w in caught]


    results = {name: seen(decorate(through_writers)) for name, decorate in
               (("njit", njit), ("njit_inline", njit_inline), ("njit_borrowing", njit_borrowing))}
    results["plain numba.njit"] = seen(numba.njit(through_plain_writers))
    # another warning numba issues while a kernel compiles (a Python list passed in) still shows
    results["other warning"] = seen(njit(total_of), [1.0, 2.0])
    print(json.dumps(results))
    """
)


def test_kernels_compile_without_the_first_class_notice_and_other_warnings_pass(tmp_path: Path) -> None:
    script = tmp_path / "kernels.py"
    script.write_text(SCRIPT)
    # a cache folder of its own: the kernels compile afresh at every run, as they do the first time
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout.splitlines()[-1])
    for name in ("njit", "njit_inline", "njit_borrowing"):
        value, warned = results[name]
        assert value == pytest.approx(2.5 + 3.0)
        assert warned == [], name
    # the premise: the same kernel compiled by plain numba gets the notice (this numba still issues it)
    value, warned = results["plain numba.njit"]
    assert value == pytest.approx(5.5)
    assert any("NumbaExperimentalFeatureWarning" in w and "First-class function type" in w for w in warned)
    value, warned = results["other warning"]
    assert value == 3.0
    assert any("NumbaPendingDeprecationWarning" in w and "reflected list" in w for w in warned), warned
    assert "First-class function type" not in done.stderr
