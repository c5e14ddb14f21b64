"""``formation-mpc tune``: a multi-objective Optuna study of the settings the paper leaves open.

A trial is a set of settings; it is scored on the same seeded noisy runs as
every other trial (common random numbers), on several paths and formations:

* success rate (maximize): goal reached, no contact (two body centres closer
  than ``2 robot.radius_m``) and no abort;
* deviation (minimize): the 95th percentile over the runs of each run's
  largest formation deviation (m);
* time (minimize): the mean over successful runs of the time to goal over the
  paper's single leader's without noise on the same path and formation (1:
  as fast as the paper; 10 when no run succeeds; see :func:`reference_times`).

The paper's Table I (the base strategy's column, no estimator) is enqueued as
the study's first trial, so the front is read against it. The study lives in
an Optuna journal file: several processes (``jobs``) and machines may share it,
and an interrupted study resumes where it stopped. Results: ``trials.csv``,
``pareto.csv``, ``best.toml`` (ready for ``run --config``) and ``pareto.png``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.experiments.sweep import run_seed
from formation_mpc.settings.schema import Settings, apply_overrides, paper_config, to_toml

OBJECTIVES = ("success_rate", "deviation_p95_m", "time_ratio")
DIRECTIONS = ("maximize", "minimize", "minimize")
NO_SUCCESS_TIME_RATIO = 10.0


@dataclass(frozen=True)
class Param:
    """One searched setting.

    Attributes
    ----------
    key : str
        ``section.field``; ``weights.q_xy`` sets the x and y entries of ``q``
        and ``qf``, ``weights.rd_omega`` the yaw-rate entry of ``rd`` and
        ``estimator.process_std`` both input noises of the filter's model.
    low, high : float
        Range (the field's unit).
    log : bool
        Sample on a log scale.
    integer : bool
        A whole number.
    choices : tuple or None
        A categorical setting's values instead of a range.
    """

    key: str
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    integer: bool = False
    choices: tuple | None = None


SPACE: tuple[Param, ...] = (
    Param("mpc.horizon", 5, 14, integer=True),
    Param("weights.q_xy", 100.0, 5000.0, log=True),
    Param("weights.formation_x", 300.0, 30000.0, log=True),
    Param("weights.formation_y", 300.0, 30000.0, log=True),
    Param("weights.formation_theta", 50.0, 5000.0, log=True),
    Param("weights.rd_omega", 0.1, 20.0, log=True),
    Param("formation.relax_sx", 0.0, 0.6),
    Param("formation.relax_sy", 0.0, 1.0),
    Param("formation.deadband_m", 0.0, 0.05),
    Param("strategy.boost_gain", 0.0, 3.0),
    Param("strategy.boost_cap", 0.0, 2.0),
    Param("strategy.unlock_gap_m", 0.1, 1.0),
    Param("strategy.peer_coupling", choices=("paper", "full")),
    Param("strategy.formation_frame", choices=("global", "path")),
    Param("estimator.enabled", choices=(False, True)),
    Param("estimator.position_std_m", 0.005, 0.1, log=True),
    Param("estimator.process_std", 0.01, 1.0, log=True),
)


def settings_value(settings: Settings, key: str) -> Any:
    """The value of searched setting ``key`` in ``settings``."""
    section, name = key.split(".")
    if key == "weights.q_xy":
        return float(settings.weights.q[0])
    if key == "weights.rd_omega":
        return float(settings.weights.rd[1])
    if key == "estimator.process_std":
        return float(settings.estimator.accel_std)
    return getattr(getattr(settings, section), name)


def apply_params(settings: Settings, params: dict[str, Any]) -> Settings:
    """``settings`` with the searched settings ``params`` (``{key: value}``) in place, validated."""
    data: dict[str, dict[str, Any]] = {}
    w = settings.weights
    for key, value in params.items():
        section, name = key.split(".")
        if key == "weights.q_xy":
            data.setdefault("weights", {}).update(
                q=[value, value, *w.q[2:]], qf=[value, value, *w.qf[2:]]
            )
        elif key == "weights.rd_omega":
            data.setdefault("weights", {})["rd"] = [w.rd[0], value]
        elif key == "estimator.process_std":
            data.setdefault("estimator", {}).update(accel_std=value, yaw_rate_std=value)
        else:
            data.setdefault(section, {})[name] = value
    return apply_overrides(settings, data, where="tune: ")


def baseline_params(strategy: str) -> dict[str, Any]:
    """The paper's Table I column of ``strategy`` as a point of :data:`SPACE` (no estimator)."""
    paper = paper_config(strategy)
    return {p.key: settings_value(paper, p.key) for p in SPACE}


# -- scoring one trial ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluation:
    """The runs every trial is scored on.

    Attributes
    ----------
    base : Settings
        Settings the searched ones are applied to (noise, strategy, tolerances).
    paths : tuple of (str, ndarray)
        Path labels and checked waypoints (m).
    formations : tuple of str
        ``formation.shape`` values.
    runs : int
        Seeded runs per path and formation.
    seed : int
        Study seed; run seeds derive from it, the formation, the path and the run.
    reference_s : dict
        ``"formation/path"`` -> the paper's single leader's time to goal without
        noise (s).
    searched : tuple of str
        Keys of :data:`SPACE` the study searches; the others keep the base's
        values (the baseline trial sets them all to Table I's).
    """

    base: Settings
    paths: tuple[tuple[str, np.ndarray], ...]
    formations: tuple[str, ...]
    runs: int
    seed: int
    reference_s: dict[str, float]
    searched: tuple[str, ...] = tuple(p.key for p in SPACE)

    def fingerprint(self) -> str:
        """What makes two studies score alike: base settings, paths, formations, runs, seed."""
        text = json.dumps(
            [
                to_toml(self.base), [(n, w.tolist()) for n, w in self.paths], self.formations, self.runs,
                self.seed, self.searched,
            ]
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def reference_times(
    paths: tuple[tuple[str, np.ndarray], ...], formations: tuple[str, ...]
) -> dict[str, float]:
    """Time to goal (s) of the paper's single leader without noise on every path and formation.

    Where it does not reach the goal with a formation (a 4-row grid on the
    turn), the square's time on the same path stands in; NaN if neither does.
    """
    from formation_mpc.api import simulate

    def time_to_goal(shape: str, waypoints: np.ndarray) -> float:
        settings = apply_overrides(paper_config("single"), {"formation": {"shape": shape}})
        ttg = simulate(settings=settings, path=waypoints).metrics["time_to_goal_s"]
        return float(ttg) if ttg is not None else math.nan

    out = {}
    for label, waypoints in paths:
        square = time_to_goal("square", waypoints)
        for shape in formations:
            own = square if shape == "square" else time_to_goal(shape, waypoints)
            out[f"{shape}/{label}"] = own if math.isfinite(own) else square
    return out


def succeeded(metrics: dict[str, Any], radius_m: float) -> bool:
    """Goal reached, no abort and no two body centres ever closer than ``2 radius_m``."""
    return metrics["outcome"] == "goal" and metrics["min_pair_distance_m"] >= 2.0 * radius_m


def score(settings: Settings, ev: Evaluation) -> dict[str, float]:
    """The objectives of :data:`OBJECTIVES` for ``settings`` over the runs of ``ev``."""
    from formation_mpc.api import simulate

    success, deviation, ratio = [], [], []
    for shape in ev.formations:
        s = apply_overrides(settings, {"formation": {"shape": shape}})
        for label, waypoints in ev.paths:
            for replicate in range(ev.runs):
                seed = run_seed(ev.seed, shape, label, replicate)
                m = simulate(settings=s, path=waypoints, seed=seed).metrics
                ok = succeeded(m, s.robot.radius_m)
                success.append(ok)
                deviation.append(m["formation_deviation_max_m"])
                reference = ev.reference_s[f"{shape}/{label}"]
                if ok and math.isfinite(reference):
                    ratio.append(m["time_to_goal_s"] / reference)
    return {
        "success_rate": float(np.mean(success)),
        "deviation_p95_m": float(np.percentile(deviation, 95)),
        "time_ratio": float(np.mean(ratio)) if ratio else NO_SUCCESS_TIME_RATIO,
    }


# -- the study -----------------------------------------------------------------------------------


def _suggest(trial: Any, p: Param) -> Any:
    if p.choices is not None:
        return trial.suggest_categorical(p.key, list(p.choices))
    if p.integer:
        return trial.suggest_int(p.key, int(p.low), int(p.high))
    return trial.suggest_float(p.key, p.low, p.high, log=p.log)


def open_study(storage_file: Path, name: str, seed: int, ev: Evaluation | None = None) -> Any:
    """The study ``name`` in the journal ``storage_file`` (created if new), its sampler seeded.

    The sampler's seed is ``seed`` plus the number of trials already in the
    study, so a fresh study with the same seed proposes the same trials and a
    resumed one goes on deterministically. With ``ev``, a new study records
    its fingerprint and an existing one must have the same.
    """
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # an interrupted trial is reported by the caller
    storage = JournalStorage(JournalFileBackend(str(storage_file)))
    existing = 0
    if _has_study(storage, name):
        existing = len(storage.get_all_trials(storage.get_study_id_from_name(name)))
    sampler = optuna.samplers.TPESampler(seed=seed + existing, multivariate=True, n_startup_trials=8)
    study = optuna.create_study(
        storage=storage, study_name=name, directions=list(DIRECTIONS), sampler=sampler, load_if_exists=True
    )
    if ev is not None:
        recorded = study.user_attrs.get("fingerprint")
        if recorded is None:
            study.set_user_attr("fingerprint", ev.fingerprint())
        elif recorded != ev.fingerprint():
            raise InputError(
                f"--storage: {storage_file} holds study {name!r} of other settings, paths, runs or seed; "
                "use the same options, another --study or another --storage"
            )
    return study


def _has_study(storage: Any, name: str) -> bool:
    return any(s.study_name == name for s in storage.get_all_studies())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_stale_trials(study: Any) -> int:
    """Mark as failed the running trials of this machine whose process is gone; return how many.

    A trial records its host and process id when it starts; one killed
    without a chance to record its end (power loss, ``kill -9``) would stay
    "running" for ever in a journal file, which has no heartbeat.
    """
    from optuna.trial import TrialState

    host = socket.gethostname()
    stale = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if t.user_attrs.get("host") == host and not _alive(int(t.user_attrs.get("pid", -1))):
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            stale += 1
    return stale


def enqueue_baseline(study: Any, strategy: str) -> bool:
    """Enqueue the paper's Table I unless the study holds it already (done, running or waiting)."""
    from optuna.trial import TrialState

    live = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
    if any(t.user_attrs.get("baseline") for t in study.get_trials(deepcopy=False, states=live)):
        return False
    study.enqueue_trial(baseline_params(strategy), user_attrs={"baseline": True})
    return True


def enqueue_settings(study: Any, settings: list[Settings]) -> int:
    """Enqueue those ``settings`` (projected on :data:`SPACE`) the study has not seen; return how many.

    Known good configurations (``--enqueue FILE``) start the search from them.
    """
    seen = [t.params for t in study.get_trials(deepcopy=False) if t.params]
    seen += [t.system_attrs.get("fixed_params") for t in study.get_trials(deepcopy=False)]
    added = 0
    searched = study.user_attrs.get("searched") or [p.key for p in SPACE]
    for s in settings:
        params = {p.key: settings_value(s, p.key) for p in SPACE if p.key in searched}
        if params not in seen:
            study.enqueue_trial(params, user_attrs={"enqueued": True})
            seen.append(params)
            added += 1
    return added


def _finished(study: Any) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING)))


def run_worker(
    storage_file: Path, name: str, seed: int, ev: Evaluation, trials: int,
    progress: Callable[[Any, int], None] | None = None,
) -> None:
    """Add trials to the study until it holds ``trials`` complete or running ones.

    Runnable in several processes at once on one journal file (each with its
    own ``seed``). Ctrl-C marks the trial in progress failed and propagates.
    """
    study = open_study(storage_file, name, seed)

    def objective(trial: Any) -> tuple[float, ...]:
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        params = {p.key: _suggest(trial, p) for p in SPACE if p.key in ev.searched}
        if trial.user_attrs.get("baseline"):
            params = baseline_params(ev.base.strategy.name)
        values = score(apply_params(ev.base, params), ev)
        for key, value in values.items():
            trial.set_user_attr(key, value)
        return tuple(values[k] for k in OBJECTIVES)

    while _finished(study) < trials:
        study.optimize(objective, n_trials=1)
        if progress is not None:
            progress(study, trials)


def _stop_worker(signum: int, frame: Any) -> None:
    """SIGTERM from the parent: stop the trial in progress once (Optuna marks it failed)."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt


def _worker_entry(args: tuple) -> None:
    """Entry of a ``--jobs`` worker process.

    Ctrl-C at a terminal reaches every process of the group; a worker ignores
    it and stops when its parent sends SIGTERM, so it is interrupted exactly
    once, fails its trial and ends quietly.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop_worker)
    try:
        run_worker(*args)
    except KeyboardInterrupt:
        pass


def run_study(
    storage_file: Path, name: str, seed: int, ev: Evaluation, trials: int, jobs: int = 1,
    progress: Callable[[Any, int], None] | None = None, start: list[Settings] | None = None,
) -> Any:
    """Prepare the study (stale trials failed, baseline and ``start`` enqueued); fill it with ``jobs``.

    This process is one of the ``jobs``; the others are spawned and share the
    journal. Returns the study.
    """
    study = open_study(storage_file, name, seed, ev)
    fail_stale_trials(study)
    study.set_user_attr("strategy", ev.base.strategy.name)
    study.set_user_attr("searched", list(ev.searched))
    enqueue_baseline(study, ev.base.strategy.name)
    enqueue_settings(study, start or [])
    if jobs == 1:
        run_worker(storage_file, name, seed, ev, trials, progress)
        return open_study(storage_file, name, seed)
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    workers = [
        context.Process(target=_worker_entry, args=((storage_file, name, seed + 7919 * j, ev, trials),))
        for j in range(1, jobs)
    ]
    for w in workers:
        w.start()
    try:
        run_worker(storage_file, name, seed, ev, trials, progress)
    except KeyboardInterrupt:
        for w in workers:
            if w.is_alive() and w.pid is not None:
                os.kill(w.pid, signal.SIGTERM)
        raise
    finally:
        for w in workers:
            w.join(timeout=60)
            if w.is_alive():
                w.terminate()
    return open_study(storage_file, name, seed)


def plan_evaluation(
    strategy: str | None,
    config_file: Path | None,
    overrides: list[str],
    paths: list[str],
    formations: list[str],
    runs: int,
    seed: int,
    searched: list[str] | None = None,
    preset: str | None = None,
) -> Evaluation:
    """Resolve and check everything a study needs before its first run (bad input raises InputError).

    ``searched``: keys of :data:`SPACE` to search (default: all); ``preset``: a named
    configuration the base starts from.
    """
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.world.scenarios import checked_waypoints

    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= 100_000:
        raise InputError(f"--runs: expected 1 to 100000 runs per path and formation, got {runs!r}")
    base = resolve_settings(strategy, config_file, overrides, preset=preset)
    for shape in formations:
        apply_overrides(base, {"formation": {"shape": shape}}, where="--formations: ")
    checked = tuple(checked_waypoints(base, p) for p in paths)
    labels = [label for label, _ in checked]
    if len(set(labels)) < len(labels):
        raise InputError(f"--paths: a path is listed twice ({', '.join(labels)})")
    keys = [p.key for p in SPACE]
    for key in searched or []:
        if key not in keys:
            raise InputError(f"--params: unknown {key!r}; expected some of {', '.join(keys)}")
    return Evaluation(
        base=base, paths=checked, formations=tuple(formations), runs=runs, seed=seed,
        reference_s=reference_times(checked, tuple(formations)),
        searched=tuple(searched) if searched else tuple(keys),
    )


def describe(trial: Any) -> str:
    """One line about a finished trial."""
    success, deviation, ratio = trial.values
    tag = " (the paper's Table I)" if trial.user_attrs.get("baseline") else ""
    return f"success {success:.3f}, deviation p95 {deviation:.3f} m, time x{ratio:.3f}{tag}"
