"""Sweeps: every strategy on every path, ``runs`` times, each run with its own seed.

A sweep is planned in full before its first run: settings resolved (and so
validated) per strategy, waypoints read and checked per path, one
:class:`SweepTask` per run with everything the run needs. A run's seed is
derived from the sweep seed, the strategy, the path and the run's replicate
number alone, so its outcome never depends on the engine, the number of
workers or which other runs are in the sweep.

Engines (:func:`engine`): ``"local"`` (a process pool; serial in this
process for one worker) and ``"dask"`` (a Dask cluster at a scheduler
address, or a local one). :func:`run_sweep` appends each finished run to
``sweep.partial.csv`` (:class:`~formation_mpc.experiments.sweep_results.Journal`) so an
interrupted sweep keeps it and ``resume`` skips it, then writes ``sweep.csv``,
``sweep.parquet`` (with pyarrow; a :class:`SweepWarning` says when it cannot) and
``summary.csv``. One sweep at a time holds its folder (a lock on it): a second
one into the same folder is refused. SIGTERM, like Ctrl-C, stops the workers
at once and keeps the journal; a worker ends with its sweep's process,
however that ends.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import logging
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.experiments.sweep_results import (
    RUN_COLUMNS,
    SUMMARY_COLUMNS,
    CellSummary,
    Journal,
    rows_csv,
    summarize,
    summary_rows,
    write_parquet,
)
from formation_mpc.outputs.io import folder_lock, write_atomic
from formation_mpc.settings.schema import Settings, resolve_settings, to_toml
from formation_mpc.world.obstacles import World


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep, with everything needed to simulate it anywhere.

    Attributes
    ----------
    run : int
        Position of the run in the sweep (0-based; rows are sorted by it).
    strategy, path : str
        Strategy name and path label.
    replicate : int
        Number of the run among those of its strategy and path (0-based).
    seed : int
        The run's own seed.
    settings : Settings
        Resolved settings of the strategy.
    waypoints : ndarray, shape (n, 2)
        Checked waypoints of the path (m), so workers need no files.
    backend : str
        Solver backend.
    duration_s : float or None
        Cap on simulated time (s).
    world : World or None
        Racks and arena the bodies must not touch (``--world``), or None.
    """

    run: int
    strategy: str
    path: str
    replicate: int
    seed: int
    settings: Settings
    waypoints: np.ndarray
    backend: str
    duration_s: float | None
    world: World | None = None


def run_seed(sweep_seed: int, strategy: str, path: str, replicate: int) -> int:
    """The seed of one run: a function of the sweep seed, strategy, path label and replicate only.

    Built with :class:`numpy.random.SeedSequence` from ``sweep_seed`` and a
    spawn key made of a SHA-256 digest of ``(strategy, path)`` and
    ``replicate``; the result is below ``2**63``.
    """
    digest = hashlib.sha256(f"{strategy}\x00{path}".encode()).digest()
    key = (int.from_bytes(digest[:8], "big"), int(replicate))
    words = np.random.SeedSequence(int(sweep_seed), spawn_key=key).generate_state(2, dtype=np.uint32)
    return (int(words[0]) << 31) ^ int(words[1])


MAX_SWEEP_RUNS = 1_000_000
"""Most runs one sweep plans."""


def plan_sweep(
    strategies: list[str],
    paths: list[str],
    runs: int,
    seed: int = 0,
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    backend: str = "dense",
    duration_s: float | None = None,
    preset: str | None = None,
    world: Path | None = None,
) -> list[SweepTask]:
    """Every run of the sweep, strategy-major, then path, then replicate.

    ``world`` is a world file (racks, arena) every run must clear; it is read
    here, once, and each task carries it.

    Raises
    ------
    InputError
        For bad settings, paths or world file (before any run starts), a
        strategy or a path label listed twice, or a non-positive number of runs.
    """
    from formation_mpc.sim.run_budget import check_run_budget
    from formation_mpc.world.formation import make_formation
    from formation_mpc.world.obstacles import load_world
    from formation_mpc.world.scenarios import build_scenario, checked_waypoints, path_labels

    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise InputError(f"runs: expected a positive whole number of runs, got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise InputError(f"seed: expected a whole number from 0 to 2**63 - 1, got {seed!r}")
    for option, items in (("strategies", strategies), ("paths", paths)):
        if not items:
            raise InputError(f"{option}: expected at least one")
        repeated = sorted({i for i in items if items.count(i) > 1})
        if repeated:
            raise InputError(f"{option}: {', '.join(repeated)} listed twice")
    total = len(strategies) * len(paths) * runs
    if total > MAX_SWEEP_RUNS:  # every run is planned, and kept in memory, before the first starts
        raise InputError(
            f"runs: {len(strategies)} strategies x {len(paths)} paths x {runs} runs is {total} runs, "
            f"more than {MAX_SWEEP_RUNS} in one sweep"
        )
    settings = {s: resolve_settings(s, config_file, overrides, preset=preset) for s in strategies}
    for name, chosen in settings.items():
        formation = make_formation(chosen.formation.shape, chosen.formation.spacing)
        check_run_budget(chosen, formation.size, duration_s)
        if runs > 1 and not has_noise(chosen):
            warnings.warn(
                f"--runs {runs}: the {name} settings draw no noise (every [noise] standard deviation is 0), "
                f"so the {runs} runs of each path are identical and their intervals have zero width; "
                "set some noise, e.g. --set noise.measurement_position_std=0.02",
                SweepWarning,
                stacklevel=2,
            )
    loaded = load_world(world) if world is not None else None
    labels = dict(zip(path_labels(paths, "paths"), paths, strict=True))
    checked: dict[tuple[str, str], np.ndarray] = {}
    for label, p in labels.items():
        for s in strategies:
            _, checked[s, p] = checked_waypoints(settings[s], p, name=label)
            if loaded is not None:  # a path along which a body would touch a rack is refused now
                build_scenario(settings[s], checked[s, p], name=label, world=loaded)
    tasks = []
    for s in strategies:
        for label, p in labels.items():
            for replicate in range(runs):
                tasks.append(
                    SweepTask(
                        run=len(tasks), strategy=s, path=label, replicate=replicate,
                        seed=run_seed(seed, s, label, replicate), settings=settings[s],
                        waypoints=checked[s, p], backend=backend, duration_s=duration_s, world=loaded,
                    )
                )
    return tasks


def has_noise(settings: Settings) -> bool:
    """Whether a run of ``settings`` draws random numbers: some ``[noise]`` standard deviation above 0."""
    noise = settings.noise
    return any(getattr(noise, f.name) > 0 for f in fields(noise) if f.name.endswith("_std"))


def plan_fingerprint(tasks: list[SweepTask]) -> dict[str, Any]:
    """What makes a sweep the same sweep: runs, seeds, settings, waypoints, backend, duration.

    A resumed sweep must have the same fingerprint as the interrupted one.
    """
    def digest(text: str) -> str:
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    fingerprint = {
        "runs": [[t.run, t.strategy, t.path, t.seed] for t in tasks],
        "settings": {t.strategy: digest(to_toml(t.settings)) for t in tasks},
        "waypoints": {f"{t.strategy}/{t.path}": digest(repr(t.waypoints.tolist())) for t in tasks},
        "backend": sorted({t.backend for t in tasks}),
        "duration_s": sorted({-1.0 if t.duration_s is None else t.duration_s for t in tasks}),
    }
    worlds = sorted({_world_digest(t.world, digest) for t in tasks if t.world is not None})
    if worlds:  # a sweep without racks keeps the fingerprint it had before worlds were possible
        fingerprint["world"] = worlds
    return fingerprint


def _world_digest(world: World, digest: Callable[[str], str]) -> str:
    """A digest of a world's racks, names and arena (not of where it was read from)."""
    arena = None if world.arena is None else world.arena.tolist()
    return digest(repr((world.racks.tolist(), list(world.names), arena)))


# -- one run -------------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """A metric as a plain Python value; non-finite numbers become None (as in metrics.json)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


@functools.cache
def _takes_seed(function: Callable[..., Any]) -> bool:
    """Whether ``function`` has a ``seed`` parameter (read once per function: ``inspect`` is slow)."""
    return "seed" in inspect.signature(function).parameters


def run_task(task: SweepTask) -> dict[str, Any]:
    """Simulate one run and return its row: ``run, strategy, path, seed`` and the metrics.

    The seed is passed to :func:`formation_mpc.api.simulate` when it accepts
    one.
    """
    from formation_mpc.api import simulate

    extra: dict[str, Any] = {}
    if _takes_seed(simulate):
        extra["seed"] = task.seed
    if task.world is not None:
        extra["world"] = task.world
    result = simulate(
        settings=task.settings, path=task.waypoints, backend=task.backend, duration_s=task.duration_s, **extra
    )
    row: dict[str, Any] = {"run": task.run, "strategy": task.strategy, "path": task.path, "seed": task.seed}
    for key, value in result.metrics.items():
        if key not in row:
            row[key] = _plain(value)
    return row


# -- engines -------------------------------------------------------------------------------------


def _ignore_interrupts() -> None:
    """Pool worker initializer: Ctrl-C is handled by the parent, which cancels the sweep.

    A worker also ends when the sweep's process does, however that ends (even
    ``kill -KILL``): on Linux the kernel sends it SIGKILL then
    (``PR_SET_PDEATHSIG``); elsewhere a watchdog thread sees its parent change.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent:  # pragma: no cover - the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:  # pragma: no cover - only where prctl is missing does this fire
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="sweep-parent-watchdog").start()


class Terminated(KeyboardInterrupt):
    """The sweep's process received SIGTERM; like Ctrl-C, the journal keeps the finished runs.

    Attributes
    ----------
    signum : int
        The signal (``signal.SIGTERM``).
    """

    def __init__(self, signum: int) -> None:
        super().__init__(f"terminated by signal {signum}")
        self.signum = signum


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """Within the block SIGTERM raises :class:`Terminated`, so the engine's cleanup runs (main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    owner = os.getpid()

    def handler(signum: int, frame: object) -> None:
        if os.getpid() != owner:  # a pool worker forked with this handler: end as SIGTERM would
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop_workers(pool: Any) -> None:
    """End a process pool's workers now, without waiting for their runs."""
    stop = getattr(pool, "terminate_workers", None)  # Python 3.14
    if stop is not None:  # pragma: no cover
        stop()
        return
    for process in list(getattr(pool, "_processes", {}).values()):
        if process.is_alive():
            process.terminate()


RunAll = Callable[[list[SweepTask]], Iterator[dict[str, Any]]]
"""An open engine: computes tasks and yields their rows as the runs finish."""

FINAL_FILES = ("sweep.csv", "sweep.parquet", "summary.csv")


@contextmanager
def _local_engine(workers: int) -> Iterator[RunAll]:
    if workers == 1:
        yield lambda tasks: (run_task(t) for t in tasks)
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_interrupts)

    def run_all(tasks: list[SweepTask]) -> Iterator[dict[str, Any]]:
        for future in as_completed([pool.submit(run_task, t) for t in tasks]):
            yield future.result()

    try:
        yield run_all
    except BaseException:
        _stop_workers(pool)  # interrupted or failed: the runs in flight are not waited for
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def _dask_engine(scheduler: str | None, workers: int) -> Iterator[RunAll]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError(
            '--engine dask needs the cluster extra: pip install "formation-mpc[cluster]"'
        ) from None
    with ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=10))
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(
                    f"--scheduler: cannot reach a Dask scheduler at {scheduler} ({exc})"
                ) from None
        submitted: list[Any] = []
        stack.callback(lambda: client.cancel(submitted) if submitted else None)

        def run_all(tasks: list[SweepTask]) -> Iterator[dict[str, Any]]:
            futures = [client.submit(run_task, t, pure=False) for t in tasks]
            submitted.extend(futures)
            for future in as_completed(futures):
                yield future.result()

        yield run_all


@contextmanager
def engine(name: str = "local", workers: int | None = None, scheduler: str | None = None) -> Iterator[RunAll]:
    """An engine, open for the duration of the ``with`` block, as a function from tasks to rows.

    The function yields the rows of its tasks as the runs finish, in any
    order. Leaving the block cancels runs that have not started.

    Parameters
    ----------
    name : str
        ``"local"``: a process pool of ``workers`` processes, or this process
        for one worker; ``"dask"``: the Dask scheduler at ``scheduler``, or a
        local Dask cluster of ``workers`` worker processes on the loopback
        interface when ``scheduler`` is None.
    workers : int, optional
        Worker processes (default: the number of CPUs); not used with a
        scheduler address.
    scheduler : str, optional
        Address of a Dask scheduler, such as ``tcp://127.0.0.1:8786``.

    Raises
    ------
    InputError
        For an unknown engine, a scheduler without the Dask engine, fewer
        than one worker, Dask not installed or a scheduler not reachable.
    """
    if name not in ("local", "dask"):
        raise InputError(f"engine: expected local or dask, got {name!r}")
    if scheduler is not None and name != "dask":
        raise InputError("scheduler: needs the dask engine")
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: expected a whole number of at least 1, got {workers!r}")
    session = _local_engine(workers) if name == "local" else _dask_engine(scheduler, workers)
    with session as run_all:
        yield run_all


def execute(
    tasks: list[SweepTask], name: str = "local", workers: int | None = None, scheduler: str | None = None
) -> list[dict[str, Any]]:
    """The rows of ``tasks``, sorted by run, computed on engine ``name`` (see :func:`engine`)."""
    with engine(name, workers, scheduler) as run_all:
        return sorted(run_all(tasks), key=lambda row: row["run"])


# -- the whole sweep -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep.

    Attributes
    ----------
    rows : list of dict
        One row per run, sorted by ``run``.
    columns : list of str
        ``RUN_COLUMNS`` then the metrics.
    summary : list of CellSummary
        Statistics per strategy and path.
    files : list of Path
        What was written.
    resumed : int
        Runs taken from the journal instead of simulated.
    """

    rows: list[dict[str, Any]]
    columns: list[str]
    summary: list[CellSummary]
    files: list[Path]
    resumed: int


def run_sweep(
    tasks: list[SweepTask],
    out_dir: Path,
    engine_name: str = "local",
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Run ``tasks`` (skipping those in the journal when resuming) and write the sweep's files.

    Writes ``sweep.json`` (the plan's fingerprint) first, appends each
    finished run to ``sweep.partial.csv``, and at the end writes
    ``sweep.csv`` (rows sorted by run), ``sweep.parquet`` when pyarrow is
    importable and ``summary.csv``, each through a temporary file and a rename.

    Parameters
    ----------
    tasks : list of SweepTask
        From :func:`plan_sweep`.
    out_dir : Path
        Folder for the files.
    engine_name, workers, scheduler
        Where the runs are computed (see :func:`engine`).
    resume : bool
        Skip the runs already in ``sweep.partial.csv``.
    progress : callable, optional
        Called as ``progress(done, total, row)`` after each finished run.

    Raises
    ------
    InputError
        When resuming a journal that belongs to another sweep.
    """
    out_dir = Path(out_dir)
    with _terminate_as_interrupt(), folder_lock(out_dir, "sweep"):
        with engine(engine_name, workers, scheduler) as run_all:
            return _run_sweep(tasks, out_dir, run_all, resume, progress)


class SweepWarning(UserWarning):
    """A sweep runs, but something asked for will not be what it seems; the message says what."""


def _run_sweep(
    tasks: list[SweepTask],
    out_dir: Path,
    run_all: RunAll,
    resume: bool,
    progress: Callable[[int, int, dict[str, Any]], None] | None,
) -> SweepResult:
    fingerprint = plan_fingerprint(tasks)
    manifest = out_dir / "sweep.json"
    if resume and manifest.exists():
        try:
            previous = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise InputError(f"--resume: {manifest} is unreadable; start the sweep anew") from None
        if previous != fingerprint:
            differs = ", ".join(k for k in fingerprint if previous.get(k) != fingerprint[k])
            raise InputError(
                f"--resume: {out_dir} holds another sweep ({differs} differ); use the same options or "
                "a new --out"
            )
    write_atomic(manifest, json.dumps(fingerprint, indent=1) + "\n")
    for name in FINAL_FILES:  # written again at the end; until then none may vouch for this sweep
        (out_dir / name).unlink(missing_ok=True)
    journal = Journal(out_dir / "sweep.partial.csv", resume)
    planned = {t.run: t for t in tasks}
    for run, row in journal.rows.items():
        task = planned.get(run)
        same = task is not None and (row["strategy"], row["path"], row["seed"]) == (
            task.strategy, task.path, task.seed
        )
        if not same:
            raise InputError(f"--resume: {journal.path} has run {run} of another sweep; use a new --out")
    resumed = len(journal.rows)
    todo = [t for t in tasks if t.run not in journal.rows]
    done = resumed
    for row in run_all(todo) if todo else ():
        journal.append(row)
        done += 1
        if progress is not None:
            progress(done, len(tasks), row)
    journal.sync()
    rows = [journal.rows[r] for r in sorted(journal.rows)]
    columns = journal.columns or list(RUN_COLUMNS)
    files = [out_dir / "sweep.csv"]
    write_atomic(files[0], rows_csv(rows, columns))
    if write_parquet(rows, columns, out_dir / "sweep.parquet"):
        files.append(out_dir / "sweep.parquet")
    else:
        warnings.warn(
            'sweep.parquet not written: it needs pyarrow (pip install "formation-mpc[parquet]"); '
            "sweep.csv holds the same rows",
            SweepWarning,
            stacklevel=2,
        )
    cells = summarize(rows)
    files.append(out_dir / "summary.csv")
    write_atomic(files[-1], rows_csv(summary_rows(cells), list(SUMMARY_COLUMNS)))
    return SweepResult(rows=rows, columns=columns, summary=cells, files=files, resumed=resumed)
