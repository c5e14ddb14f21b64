"""The kernel caches are cleared when any kernel source changes (numba keys each on its own file)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from formation_mpc.core.jit import STAMP, clear_stale_caches


def _tree(root: Path) -> tuple[Path, Path, Path]:
    (root / "core" / "__pycache__").mkdir(parents=True)
    (root / "sim" / "__pycache__").mkdir(parents=True)
    kernel = root / "sim" / "kern.py"
    kernel.write_text("@njit\ndef f(x):\n    return x\n")
    (root / "cli.py").write_text("def main():\n    pass\n")
    cached = root / "sim" / "__pycache__" / "kern.f-1.py311.nbi"
    cached.write_bytes(b"index")
    return kernel, root / "cli.py", cached


def test_caches_go_when_a_kernel_source_changes_and_stay_otherwise(tmp_path: Path) -> None:
    kernel, plain, cached = _tree(tmp_path)
    assert clear_stale_caches(tmp_path)  # no stamp yet: whatever is cached may be stale
    assert not cached.exists() and (tmp_path / "core" / "__pycache__" / STAMP).is_file()
    cached.write_bytes(b"index")  # numba writes its caches again
    assert not clear_stale_caches(tmp_path) and cached.exists()
    plain.write_text("def main():\n    return 1\n")  # not a kernel source: caches kept
    assert not clear_stale_caches(tmp_path) and cached.exists()
    kernel.write_text("@njit\ndef f(x):\n    return 2 * x\n")
    os.utime(kernel, ns=(1, 1))  # a change of content and time
    assert clear_stale_caches(tmp_path) and not cached.exists()


def test_a_folder_that_cannot_be_written_is_left_alone(tmp_path: Path) -> None:
    kernel, _plain, cached = _tree(tmp_path)
    (tmp_path / "core" / "__pycache__").rmdir()
    (tmp_path / "core" / "__pycache__").write_text("not a folder")  # the stamp cannot be written
    assert not clear_stale_caches(tmp_path)
    assert kernel.exists() and cached.exists()


def test_borrowing_kernels_compile_without_reference_counting() -> None:
    """On the numba the project supports, ``njit_borrowing`` really drops the reference counts: a
    kernel that returns a new array does not compile (it does with them), one that only reads its
    arguments compiles and runs."""
    pytest.importorskip("numba")
    import numpy as np

    from formation_mpc.core.jit import borrowing_supported, jit_available, njit_borrowing

    if not jit_available():
        pytest.skip("NUMBA_DISABLE_JIT is set: nothing compiles")

    assert borrowing_supported()

    def total(values: np.ndarray) -> float:
        acc = 0.0
        for v in values:
            acc += v
        return acc

    def doubled(values: np.ndarray) -> np.ndarray:
        return values * 2.0

    assert njit_borrowing(total)(np.arange(4.0)) == 6.0
    with pytest.raises(Exception, match="Only accept returning of array passed into the function"):
        njit_borrowing(doubled)(np.arange(4.0))
