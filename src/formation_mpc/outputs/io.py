"""Writing runs to disk: trajectory CSV, metrics JSON, resolved config TOML.

Every file is written to a temporary name in the same folder and renamed when
complete, so an interrupted or failed run leaves nothing half-written.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

TRAJECTORY_COLUMNS = ("t", "robot", "x", "y", "theta", "v", "a", "omega", "ref_x", "ref_y")
RUN_FILES = (
    "metrics.json", "trajectory.csv", "config.toml", "figure.png", "animation.gif", "animation.mp4",
    "run.mcap", "log.npz", "view.html",
)
"""Every file a run may write into its folder (a new kind of run file is added here): a run into an old
run's folder first removes them all, so none of the old run's is left beside the new run's."""


@contextmanager
def folder_lock(out_dir: Path, what: str = "run") -> Iterator[None]:
    """Hold ``out_dir`` for one writer (an advisory lock on the folder, released however the process ends).

    Two sweeps, runs or comparisons writing into the same folder at once
    would mix their files; the second is refused instead. Without
    ``fcntl`` (Windows) there is no lock.

    Raises
    ------
    InputError
        When another process holds the folder.
    """
    from formation_mpc.errors import InputError

    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(out_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(
                f"{out_dir}: in use by another {what} that is still running; wait for it to end or write "
                "into another folder"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock


def write_atomic(path: Path, text: str | bytes) -> None:
    """Write ``text`` (or bytes) to ``path`` through a temporary file and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if isinstance(text, bytes):
            with os.fdopen(fd, "wb") as binary:
                binary.write(text)
        else:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
                handle.write(text)
        # mkstemp creates 0600; give the file the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def planned(log: Any) -> np.ndarray:
    """``(S, n)``: True where a robot planned at a step (False while the team brakes after a break).

    A braking step logs no reference and no prediction: they are all zero (or
    not finite) in the log.
    """
    refs = np.nan_to_num(np.asarray(log.references, dtype=float))
    preds = np.nan_to_num(np.asarray(log.predictions, dtype=float))
    return np.any(refs != 0.0, axis=2) | np.any(preds.reshape(*preds.shape[:2], -1) != 0.0, axis=2)


def trajectory_csv(log: Any) -> str:
    """The run as long-format CSV: one row per robot per state (see ``TRAJECTORY_COLUMNS``).

    Row ``k`` holds the state at ``t[k]``, the input applied from it and the
    first reference of that step's horizon. The last rows (``t[S]``, one per
    robot) hold the final state, the one the run ended in (at the goal, at
    rest after a break, or when time ran out); no input is applied from it and
    no reference is planned for it, so ``a, omega, ref_x, ref_y`` are empty
    there. They are empty too where a robot planned nothing (while the team
    brakes after a formation break: the braking input is written, but no
    reference is in force). An empty cell reads as NaN (pandas, numpy).
    """
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(TRAJECTORY_COLUMNS)
    steps = log.steps
    n = log.states.shape[1]
    has_plan = planned(log)

    def cells(values: Any) -> list[str]:
        return [f"{v:.6f}" if math.isfinite(v) else "" for v in (float(c) for c in values)]

    for k in range(steps + 1):
        for i in range(n):
            u = cells(log.inputs[k, i]) if k < steps else ["", ""]
            ref = cells(log.references[k, i, :2]) if k < steps and has_plan[k, i] else ["", ""]
            writer.writerow([f"{log.t[k]:.4f}", i, *cells(log.states[k, i]), *u, *ref])
    return out.getvalue()


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def metrics_json(metrics: dict[str, Any]) -> str:
    """Metrics as indented JSON (non-finite numbers become null)."""
    return json.dumps(_jsonable(metrics), indent=2) + "\n"


def write_run(
    out_dir: Path, log: Any, metrics: dict[str, Any], config_toml: str, archive: bytes | None = None
) -> None:
    """Write ``trajectory.csv``, ``config.toml``, ``log.npz`` and, last, ``metrics.json`` into ``out_dir``.

    The files an earlier run left (``RUN_FILES``: its metrics, log, figure,
    animation, view, MCAP) are removed first, so a folder holds a ``metrics.json``
    only beside the files of the same, complete run, and no old figure beside
    a new trajectory. Other files in the folder are left alone. ``archive`` is
    the ``log.npz`` content (:func:`formation_mpc.outputs.run_archive.archive_bytes`),
    skipped when None.
    """
    out_dir = Path(out_dir)
    with folder_lock(out_dir):
        for name in RUN_FILES:  # metrics.json first: it vouches for the rest
            (out_dir / name).unlink(missing_ok=True)
        write_atomic(out_dir / "trajectory.csv", trajectory_csv(log))
        write_atomic(out_dir / "config.toml", config_toml)
        if archive is not None:
            write_atomic(out_dir / "log.npz", archive)
        write_atomic(out_dir / "metrics.json", metrics_json(metrics))


def read_trajectory(path: Path) -> dict[str, np.ndarray]:
    """Read a ``trajectory.csv`` back as columns of floats."""
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    return {c: np.array([float(r[c]) if r[c] != "" else math.nan for r in rows]) for c in TRAJECTORY_COLUMNS}
