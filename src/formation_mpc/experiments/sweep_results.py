"""Sweep results: rows as CSV text, the journal of finished runs, Parquet, the summary statistics.

A row is one run: ``run, strategy, path, seed`` and the run's metrics. Cells
are written so that reading them back and writing them again gives the same
text, which lets a resumed sweep's rows match those of an uninterrupted one.
"""

from __future__ import annotations

import csv
import io
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_mpc.errors import InputError
from formation_mpc.experiments.intervals import Interval, t_interval, wilson_interval

RUN_COLUMNS = ("run", "strategy", "path", "seed")
"""The first columns of ``sweep.csv``; the metrics of ``metrics.json`` follow."""

WALL_TIME_COLUMNS = (
    "wall_time_s", "realtime_factor", "solve_time_median_us", "robot_step_time_median_us",
    "filter_time_median_us",
)
"""Machine-dependent columns: kept in ``sweep.csv``, left out when comparing runs across machines."""

SUMMARY_METRICS = ("time_to_goal_s", "formation_deviation_mean_m", "formation_deviation_max_m")
"""Metrics summarized per strategy and path by a mean and its t-interval."""

_TEXT_COLUMNS = ("strategy", "path")


# -- rows in CSV ---------------------------------------------------------------------------------


def format_cell(value: Any) -> str:
    """A row value as CSV text: None is empty, floats in their shortest exact form."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(float(value))  # float() so numpy floats print as plain numbers
    return str(value)


def parse_cell(column: str, text: str) -> Any:
    """The value of a CSV cell written by :func:`format_cell` (numbers, booleans, None, text)."""
    if column in _TEXT_COLUMNS:
        return text
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def rows_csv(rows: Iterable[dict[str, Any]], columns: list[str]) -> str:
    """``rows`` as CSV text with a header of ``columns``."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([format_cell(row.get(c)) for c in columns])
    return out.getvalue()


SYNC_INTERVAL_S = 1.0
"""Longest time (s) between two syncs of the journal to disk: a line reaches the operating system at
once (it survives the sweep being killed), the disk within this long (a machine crash loses at most
this much), without a ~5 ms ``fsync`` per run of a fast sweep."""


class Journal:
    """``sweep.partial.csv``: one line appended per finished run, flushed at once, synced to disk often.

    Each line is written and flushed to the operating system as its run
    finishes, so a killed or interrupted sweep keeps it; the file is synced to
    disk at most :data:`SYNC_INTERVAL_S` after a line, and by :meth:`sync`.

    Parameters
    ----------
    path : Path
        The journal file.
    resume : bool
        Keep the rows already in the file (dropping a last line cut short by
        an interruption); otherwise start it anew.
    """

    def __init__(self, path: Path, resume: bool) -> None:
        self.path = Path(path)
        self.columns: list[str] | None = None
        self.rows: dict[int, dict[str, Any]] = {}
        self._synced = time.monotonic()
        self._unsynced = False
        if resume and self.path.exists():
            self._load()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("", encoding="utf-8")

    def _load(self) -> None:
        text = self.path.read_text(encoding="utf-8")
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # a line cut short by the interruption
            self.path.write_text(text, encoding="utf-8")
        lines = list(csv.reader(io.StringIO(text)))
        if not lines:
            return
        self.columns = lines[0]
        if self.columns[: len(RUN_COLUMNS)] != list(RUN_COLUMNS):
            raise InputError(f"{self.path}:1: expected a sweep journal starting with {','.join(RUN_COLUMNS)}")
        for number, cells in enumerate(lines[1:], start=2):
            if len(cells) != len(self.columns):
                raise InputError(
                    f"{self.path}:{number}: expected {len(self.columns)} values, got {len(cells)}"
                )
            row = {c: parse_cell(c, v) for c, v in zip(self.columns, cells, strict=True)}
            if not isinstance(row["run"], int):
                raise InputError(f"{self.path}:{number}: run is not a whole number: {cells[0]!r}")
            self.rows[row["run"]] = row

    def append(self, row: dict[str, Any]) -> None:
        """Write ``row`` as one line and flush it; sync the file when the last sync is old."""
        columns = list(row)
        new_file = self.columns is None
        if new_file:
            self.columns = columns
        elif columns != self.columns:
            raise InputError(
                f"{self.path}: its columns differ from this version's metrics; start the sweep anew "
                "(without --resume)"
            )
        with open(self.path, "a", encoding="utf-8", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            if new_file:
                writer.writerow(columns)
            writer.writerow([format_cell(row[c]) for c in columns])
            handle.flush()
            self._unsynced = True
            if time.monotonic() - self._synced >= SYNC_INTERVAL_S:
                self._sync(handle.fileno())
        self.rows[row["run"]] = row

    def sync(self) -> None:
        """Sync the lines written since the last sync to disk (nothing to do when there are none)."""
        if self._unsynced:
            with open(self.path, "a", encoding="utf-8") as handle:
                self._sync(handle.fileno())

    def _sync(self, fd: int) -> None:
        os.fsync(fd)
        self._synced = time.monotonic()
        self._unsynced = False


# -- summary -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CellSummary:
    """Statistics of the runs of one strategy on one path.

    Attributes
    ----------
    strategy, path : str
    runs : int
    success : Interval
        Share of runs that reached the goal, with Wilson's 95% score interval.
    metrics : dict of str to Interval
        Mean and Student's t 95% interval of each of ``SUMMARY_METRICS``
        (time to goal over the runs that reached it).
    """

    strategy: str
    path: str
    runs: int
    success: Interval
    metrics: dict[str, Interval]


def summarize(rows: list[dict[str, Any]], confidence: float = 0.95) -> list[CellSummary]:
    """One :class:`CellSummary` per strategy and path, in the order they first appear in ``rows``."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        cells.setdefault((row["strategy"], row["path"]), []).append(row)
    out = []
    for (strategy, path), members in cells.items():
        successes = sum(1 for r in members if r.get("reached_goal") is True)
        out.append(
            CellSummary(
                strategy=strategy,
                path=path,
                runs=len(members),
                success=wilson_interval(successes, len(members), confidence),
                metrics={m: t_interval([r.get(m) for r in members], confidence) for m in SUMMARY_METRICS},
            )
        )
    return out


SUMMARY_COLUMNS = (
    "strategy", "path", "runs", "successes", "success_rate", "success_rate_low", "success_rate_high",
    *(f"{m}_{part}" for m in SUMMARY_METRICS for part in ("n", "mean", "low", "high")),
)
"""Columns of ``summary.csv``: intervals are 95%, Wilson's for the rate, Student's t for means."""


def summary_rows(cells: list[CellSummary]) -> list[dict[str, Any]]:
    """The rows of ``summary.csv`` (see ``SUMMARY_COLUMNS``)."""
    rows = []
    for c in cells:
        row: dict[str, Any] = {
            "strategy": c.strategy, "path": c.path, "runs": c.runs,
            "successes": int(round((c.success.estimate or 0.0) * c.runs)),
            "success_rate": c.success.estimate, "success_rate_low": c.success.low,
            "success_rate_high": c.success.high,
        }
        for m, interval in c.metrics.items():
            row.update({f"{m}_n": interval.n, f"{m}_mean": interval.estimate,
                        f"{m}_low": interval.low, f"{m}_high": interval.high})
        rows.append(row)
    return rows


def summary_table(cells: list[CellSummary]) -> str:
    """A plain-text table of the summary: mean [95% interval] per strategy and path."""

    def show(interval: Interval, digits: int) -> str:
        if interval.estimate is None:
            return "n/a"
        if interval.low is None or interval.high is None:
            return f"{interval.estimate:.{digits}f} (n={interval.n})"
        return f"{interval.estimate:.{digits}f} [{interval.low:.{digits}f}, {interval.high:.{digits}f}]"

    header = ("strategy", "path", "runs", "success rate", "time to goal (s)", "deviation mean (m)",
              "deviation max (m)")
    lines = [header]
    for c in cells:
        lines.append((
            c.strategy, c.path, str(c.runs), show(c.success, 2),
            show(c.metrics["time_to_goal_s"], 2), show(c.metrics["formation_deviation_mean_m"], 4),
            show(c.metrics["formation_deviation_max_m"], 4),
        ))
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    text = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip() for line in lines]
    text.append("mean [95% interval]: Wilson score interval for the success rate, Student's t for the means;")
    text.append("time to goal over the runs that reached it; (n=1): one run, no interval")
    return "\n".join(text) + "\n"


def write_parquet(rows: list[dict[str, Any]], columns: list[str], path: Path) -> bool:
    """Write ``rows`` as Parquet through a temporary file; False when pyarrow is not importable."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return True
