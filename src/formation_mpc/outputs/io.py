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
from pathlib import Path
from typing import Any

import numpy as np

TRAJECTORY_COLUMNS = ("t", "robot", "x", "y", "theta", "v", "a", "omega", "ref_x", "ref_y")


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

    A ``metrics.json`` left by an earlier run is removed first, so a folder
    holds a ``metrics.json`` only beside the files of the same, complete run.
    ``archive`` is the ``log.npz`` content
    (:func:`formation_mpc.outputs.run_archive.archive_bytes`), skipped when None.
    """
    out_dir = Path(out_dir)
    (out_dir / "metrics.json").unlink(missing_ok=True)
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
