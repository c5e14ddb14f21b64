"""Speed measurements: solver, robot and simulation step times, real-time margin, scaling.

Everything here measures in this process and returns plain dataclasses (see
:meth:`BenchReport.to_dict` for the JSON layout); ``formation-mpc bench`` prints
:func:`format_report` and writes the dictionary. Ratios are always measured
side by side in the same run, because the machines this runs on are shared:

* the compiled fast path against the readable reference path (same scenario,
  runs interleaved), with the largest difference of their applied inputs;
* the dense backend against the CVXPY oracle on the *same* logged MPC problems
  (a sample of the problems the controllers solved, re-solved by both).

Definitions (all times wall clock, ``time.perf_counter``):

* QP time: one ``backend.solve`` (condensing plus DAQP), as the backend logs it;
* robot step: one :meth:`RobotController.solve` (every re-linearization, its
  rollouts, condensing and solves);
* simulation step: one pass of the loop for the whole team (references and cost
  terms of every robot, every robot's control step, the plant, the log),
  taken between consecutive calls of :meth:`Simulation.measure`;
* real-time factor: simulated time / wall time of :meth:`Simulation.run`;
* real-time margin: the control budget ``dt`` over the slowest robot's control
  step of each simulation step (robots plan on their own computers, so each one
  has the whole budget).
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from formation_mpc.qp.problem import MpcProblem
from formation_mpc.settings.schema import Settings, resolve_settings
from formation_mpc.world.scenarios import PAPER_PATHS, Scenario, build_scenario


@dataclass
class TimeStats:
    """Summary of a set of durations, in microseconds."""

    median_us: float
    p90_us: float
    p99_us: float
    max_us: float
    count: int

    @classmethod
    def of(cls, seconds: np.ndarray | list[float]) -> TimeStats:
        """Stats of durations given in seconds (zeros when there are none)."""
        us = np.asarray(seconds, dtype=float).ravel() * 1e6
        if us.size == 0:
            return cls(0.0, 0.0, 0.0, 0.0, 0)
        p50, p90, p99 = np.percentile(us, [50, 90, 99])
        return cls(float(p50), float(p90), float(p99), float(us.max()), int(us.size))


@dataclass
class RunTiming:
    """Timings of one or more repeated simulations of one scenario with one path (fast or reference)."""

    wall_time_s: float
    sim_time_s: float
    steps: int
    qp: TimeStats
    robot_step: TimeStats
    sim_step: TimeStats
    worst_robot_step: TimeStats
    steps_over_budget: int
    iterations_mean: float
    iterations_max: int
    outcome: str
    inputs: np.ndarray = field(repr=False)
    problems: list[MpcProblem] = field(default_factory=list, repr=False)

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")


@dataclass
class OracleComparison:
    """Dense backend and CVXPY oracle on the same sample of logged problems."""

    samples: int
    dense: TimeStats
    cvxpy: TimeStats
    speed_ratio: float
    max_input_diff: float
    dense_back_to_back: TimeStats


@dataclass
class ScenarioBench:
    """Speed of one paper scenario (strategy x path)."""

    strategy: str
    path: str
    fast: RunTiming
    reference: RunTiming | None
    oracle: OracleComparison | None
    budget_s: float

    def to_dict(self) -> dict[str, Any]:
        """The JSON record of this scenario (see :meth:`BenchReport.to_dict`)."""
        f = self.fast
        worst = f.worst_robot_step
        out: dict[str, Any] = {
            "strategy": self.strategy,
            "path": self.path,
            "outcome": f.outcome,
            "steps": f.steps,
            "sim_time_s": f.sim_time_s,
            "wall_time_s": f.wall_time_s,
            "realtime_factor": f.realtime_factor,
            "qp_us": asdict(f.qp),
            "robot_step_us": asdict(f.robot_step),
            "sim_step_us": asdict(f.sim_step),
            "iterations_mean": f.iterations_mean,
            "iterations_max": f.iterations_max,
            "realtime": {
                "budget_ms": self.budget_s * 1e3,
                "worst_robot_step_us": asdict(worst),
                "margin_median": _ratio(self.budget_s * 1e6, worst.median_us),
                "margin_min": _ratio(self.budget_s * 1e6, worst.max_us),
                "steps_over_budget": f.steps_over_budget,
            },
            "reference_path": None,
            "dense_vs_cvxpy": None,
        }
        if self.reference is not None:
            r = self.reference
            out["reference_path"] = {
                "wall_time_s": r.wall_time_s,
                "realtime_factor": r.realtime_factor,
                "qp_us": asdict(r.qp),
                "robot_step_us": asdict(r.robot_step),
                "sim_step_us": asdict(r.sim_step),
                "speedup_qp": _ratio(r.qp.median_us, f.qp.median_us),
                "speedup_robot_step": _ratio(r.robot_step.median_us, f.robot_step.median_us),
                "speedup_sim": _ratio(r.wall_time_s, f.wall_time_s),
                "max_input_diff": _input_diff(f.inputs, r.inputs),
            }
        if self.oracle is not None:
            o = self.oracle
            out["dense_vs_cvxpy"] = {
                "samples": o.samples,
                "dense_us": asdict(o.dense),
                "cvxpy_us": asdict(o.cvxpy),
                "speed_ratio": o.speed_ratio,
                "max_input_diff": o.max_input_diff,
                "dense_back_to_back_us": asdict(o.dense_back_to_back),
                "speed_ratio_back_to_back": _ratio(o.cvxpy.median_us, o.dense_back_to_back.median_us),
            }
        return out


@dataclass
class ScalingPoint:
    """Speed of a 5 s (or shorter) run at one value of the scaled quantity."""

    label: str
    value: float
    timing: RunTiming
    extra: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON record of this point."""
        t = self.timing
        return {
            self.label: self.value,
            **self.extra,
            "steps": t.steps,
            "sim_time_s": t.sim_time_s,
            "wall_time_s": t.wall_time_s,
            "realtime_factor": t.realtime_factor,
            "qp_us": asdict(t.qp),
            "robot_step_us": asdict(t.robot_step),
            "sim_step_us": asdict(t.sim_step),
            "iterations_mean": t.iterations_mean,
        }


@dataclass
class BenchReport:
    """Everything ``formation-mpc bench`` measured."""

    machine: dict[str, Any]
    options: dict[str, Any]
    scenarios: list[ScenarioBench]
    horizon_scaling: list[ScalingPoint]
    path_length_scaling: list[ScalingPoint]
    robots_scaling: list[ScalingPoint]
    targets: dict[str, Any] | None = None
    run_kinds: list[dict[str, Any]] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout: ``machine``, ``options``, ``scenarios``, ``horizon_scaling``,
        ``path_length_scaling``, ``path_length_cost_ratio`` (median simulation step on the
        longest aisle over the shortest), ``robots_scaling``, ``targets`` and ``run_kinds``
        (:mod:`formation_mpc.experiments.run_kinds`)."""
        lengths = self.path_length_scaling
        ratio = None
        if len(lengths) >= 2:
            ratio = _ratio(lengths[-1].timing.sim_step.median_us, lengths[0].timing.sim_step.median_us)
        return {
            "machine": self.machine,
            "options": self.options,
            "scenarios": [s.to_dict() for s in self.scenarios],
            "horizon_scaling": [p.to_dict() for p in self.horizon_scaling],
            "path_length_scaling": [p.to_dict() for p in lengths],
            "path_length_cost_ratio": ratio,
            "robots_scaling": [p.to_dict() for p in self.robots_scaling],
            "targets": self.targets,
            "run_kinds": self.run_kinds,
        }


def _ratio(a: float, b: float) -> float | None:
    return float(a / b) if b > 0 else None


def _input_diff(a: np.ndarray, b: np.ndarray) -> float | None:
    """Largest difference of two runs' applied inputs, or None when their lengths differ."""
    return float(np.max(np.abs(a - b))) if a.shape == b.shape and a.size else None


def machine_info() -> dict[str, Any]:
    """CPU, core count and library versions of this machine (for the report)."""
    import os

    from formation_mpc.core.jit import jit_available

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    from importlib.metadata import PackageNotFoundError, version

    for name in ("numpy", "scipy", "daqp", "numba", "cvxpy", "clarabel"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {
        "cpu": cpu,
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "compiled_kernels": jit_available(),
        **versions,
    }


def time_run(
    scenario: Scenario,
    fast: bool = True,
    duration_s: float | None = None,
    keep_problems: bool = False,
) -> RunTiming:
    """Simulate ``scenario`` once with the dense backend and collect its timings.

    Parameters
    ----------
    scenario : Scenario
        What to simulate.
    fast : bool
        The compiled fast path (``True``) or the readable reference path.
    duration_s : float, optional
        Cap on simulated time (s).
    keep_problems : bool
        Keep every solved :class:`MpcProblem` in :attr:`RunTiming.problems`.
    """
    from formation_mpc.qp.dense import DenseBackend
    from formation_mpc.sim.simulation import Simulation

    n = scenario.formation.size
    from formation_mpc.qp.reference import ReferenceBackend

    backend = DenseBackend if fast else ReferenceBackend
    sim = Simulation(scenario, duration_s=duration_s, backends=[backend() for _ in range(n)])
    for controller in sim.controllers:
        controller.keep_problems = keep_problems
    log = sim.run()
    sim_steps = log.sim_step_times_s  # each step's time, measured in the step itself
    dt = scenario.settings.mpc.dt
    worst = np.max(log.step_times_s, axis=1) if log.steps else np.zeros(0)
    problems = [p for c in sim.controllers for p in c.problems] if keep_problems else []
    return RunTiming(
        wall_time_s=float(log.wall_time_s),
        sim_time_s=float(log.steps * dt),
        steps=int(log.steps),
        qp=TimeStats.of(log.qp_times_s),
        robot_step=TimeStats.of(log.step_times_s),
        sim_step=TimeStats.of(sim_steps),
        worst_robot_step=TimeStats.of(worst),
        steps_over_budget=int(np.sum(worst > dt)),
        iterations_mean=float(np.mean(log.iterations)) if log.steps else 0.0,
        iterations_max=int(np.max(log.iterations)) if log.steps else 0,
        outcome=str(log.outcome),
        inputs=np.asarray(log.inputs),
        problems=problems,
    )


def best_of(runs: list[RunTiming]) -> RunTiming:
    """The run of median wall time among repeats (the typical one, not the luckiest)."""
    order = np.argsort([r.wall_time_s for r in runs])
    return runs[int(order[(len(runs) - 1) // 2])]


def compare_oracle(problems: list[MpcProblem], samples: int) -> OracleComparison | None:
    """Re-solve an evenly spaced sample of ``problems`` with DAQP and CVXPY, interleaved.

    Returns None when CVXPY is not installed. Times are wall times of each
    backend's ``solve`` call (CVXPY's includes building the problem, as it does
    in a simulation). Interleaved with CVXPY, each DAQP solve starts with caches
    CVXPY has just flushed, so it is slower than in a simulation loop; the same
    sample solved back to back by DAQP alone is reported beside it.
    """
    try:
        from formation_mpc.qp.cvxpy_ import CvxpyBackend

        oracle = CvxpyBackend()
    except ImportError:
        return None
    from formation_mpc.qp.dense import DenseBackend

    dense = DenseBackend()
    if not problems or samples <= 0:
        return None
    picks = np.unique(np.linspace(0, len(problems) - 1, min(samples, len(problems))).astype(int))
    t_dense, t_oracle, diffs = [], [], []
    for i in picks:
        problem = problems[int(i)]
        start = time.perf_counter()
        a = dense.solve(problem)
        t_dense.append(time.perf_counter() - start)
        start = time.perf_counter()
        b = oracle.solve(problem)
        t_oracle.append(time.perf_counter() - start)
        if a.ok and b.ok:
            diffs.append(float(np.max(np.abs(a.u - b.u))))
    t_alone = []
    for _ in range(3):
        for i in picks:
            start = time.perf_counter()
            dense.solve(problems[int(i)])
            t_alone.append(time.perf_counter() - start)
    d, c = TimeStats.of(t_dense), TimeStats.of(t_oracle)
    return OracleComparison(
        samples=len(picks),
        dense=d,
        cvxpy=c,
        speed_ratio=float(c.median_us / d.median_us) if d.median_us > 0 else float("nan"),
        max_input_diff=max(diffs) if diffs else float("nan"),
        dense_back_to_back=TimeStats.of(t_alone),
    )


def bench_scenario(
    strategy: str,
    path: str,
    repeats: int = 3,
    oracle_samples: int = 30,
    reference: bool = True,
) -> ScenarioBench:
    """Time one paper scenario: fast path (``repeats`` runs), reference path, oracle sample.

    The fast and reference runs alternate so that both see the same machine load.
    """
    settings = resolve_settings(strategy, None, [])
    scenario = build_scenario(settings, path)
    fast_runs, reference_runs = [], []
    for _ in range(max(1, repeats)):
        fast_runs.append(time_run(scenario, fast=True))
        if reference:
            reference_runs.append(time_run(scenario, fast=False))
    kept = time_run(scenario, fast=True, keep_problems=oracle_samples > 0)
    oracle = compare_oracle(kept.problems, oracle_samples) if oracle_samples > 0 else None
    return ScenarioBench(
        strategy=strategy,
        path=path,
        fast=best_of(fast_runs),
        reference=best_of(reference_runs) if reference_runs else None,
        oracle=oracle,
        budget_s=settings.mpc.dt,
    )


def aisle_waypoints(length_m: float, spacing_m: float = 5.0) -> np.ndarray:
    """A straight aisle along x from 0 to ``length_m`` as waypoints every ``spacing_m`` (m)."""
    count = max(2, int(round(length_m / spacing_m)) + 1)
    return np.column_stack([np.linspace(0.0, length_m, count), np.zeros(count)])


def scale_horizon(
    horizons: tuple[int, ...], duration_s: float, repeats: int, strategy: str = "dual", path: str = "curved"
) -> list[ScalingPoint]:
    """Speed at each horizon ``T`` over ``duration_s`` simulated seconds."""
    points = []
    for horizon in horizons:
        settings = resolve_settings(strategy, None, [f"mpc.horizon={horizon}"])
        scenario = build_scenario(settings, path)
        runs = [time_run(scenario, duration_s=duration_s) for _ in range(max(1, repeats))]
        points.append(ScalingPoint("horizon", horizon, best_of(runs)))
    return points


def scale_path_length(
    lengths_m: tuple[float, ...], duration_s: float, repeats: int, strategy: str = "dual"
) -> list[ScalingPoint]:
    """Speed on straight aisles of each length over ``duration_s`` simulated seconds.

    The runs of all lengths alternate so that they see the same machine load.
    """
    settings: Settings = resolve_settings(strategy, None, [])
    scenarios = []
    build_times = []
    for length in lengths_m:
        start = time.perf_counter()
        scenarios.append(build_scenario(settings, aisle_waypoints(length), name=f"aisle_{length:g}m"))
        build_times.append(time.perf_counter() - start)
    runs: list[list[RunTiming]] = [[] for _ in lengths_m]
    for _ in range(max(1, repeats)):
        for j, scenario in enumerate(scenarios):
            runs[j].append(time_run(scenario, duration_s=duration_s))
    return [
        ScalingPoint(
            "length_m",
            float(length),
            best_of(runs[j]),
            {"samples": float(len(scenarios[j].centerline)), "build_time_s": build_times[j]},
        )
        for j, length in enumerate(lengths_m)
    ]


def scale_robots(
    grids: tuple[tuple[int, int], ...], duration_s: float, repeats: int, strategy: str = "dual"
) -> list[ScalingPoint]:
    """Speed of ``rows x cols`` grid teams (0.5 m apart) on the straight path over ``duration_s``.

    The runs of all team sizes alternate so that they see the same machine load.
    """
    scenarios = []
    for rows, cols in grids:
        settings = resolve_settings(strategy, None, [f"formation.shape=grid:{rows}x{cols}:0.5"])
        scenarios.append(build_scenario(settings, "straight"))
    runs: list[list[RunTiming]] = [[] for _ in grids]
    for _ in range(max(1, repeats)):
        for j, scenario in enumerate(scenarios):
            runs[j].append(time_run(scenario, duration_s=duration_s))
    points = []
    for j, (rows, cols) in enumerate(grids):
        timing = best_of(runs[j])
        n = rows * cols
        points.append(
            ScalingPoint("robots", n, timing, {"sim_step_per_robot_us": timing.sim_step.median_us / n})
        )
    return points


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel before anything is timed."""
    settings = resolve_settings("dual", None, [])
    time_run(build_scenario(settings, "curved"), duration_s=5 * settings.mpc.dt)


def run_bench(
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
) -> BenchReport:
    """All measurements of ``formation-mpc bench``.

    Parameters
    ----------
    quick : bool
        A short version: one repeat, a few oracle samples, horizons 5 and 10,
        teams of 4 and 8, 1 s runs for scaling, no reference path except on
        one scenario.
    progress : callable, optional
        Called with a short message before each measurement.
    """
    say = progress or (lambda _message: None)
    repeats = 1 if quick else 3
    oracle_samples = 4 if quick else 30
    scaling_s = 1.0 if quick else 5.0
    horizons = (5, 10) if quick else (5, 10, 20, 40)
    lengths = (20.0, 2000.0)
    say("warming up the compiled kernels")
    warm_up()
    scenarios = []
    for strategy in ("single", "dual"):
        for path in PAPER_PATHS:
            say(f"scenario {strategy} {path}")
            with_reference = not quick or (strategy, path) == ("dual", "curved")
            scenarios.append(bench_scenario(strategy, path, repeats, oracle_samples, with_reference))
    say("horizon scaling")
    horizon_points = scale_horizon(horizons, scaling_s, repeats)
    say("path length scaling")
    length_points = scale_path_length(lengths, scaling_s, repeats)
    say("team size scaling")
    teams = ((2, 2), (2, 4)) if quick else ((2, 2), (2, 4), (4, 4), (8, 8))
    robot_points = scale_robots(teams, scaling_s, repeats)
    from formation_mpc.experiments.targets import measure_targets

    targets = measure_targets(quick=quick, progress=say)
    say("run kinds: noise, the estimator, the hybrid mode, a user controller, step()")
    from formation_mpc.experiments.run_kinds import measure_run_kinds

    kinds = measure_run_kinds(repeats)
    return BenchReport(
        machine=machine_info(),
        options={
            "quick": quick,
            "repeats": repeats,
            "oracle_samples": oracle_samples,
            "scaling_duration_s": scaling_s,
        },
        scenarios=scenarios,
        horizon_scaling=horizon_points,
        path_length_scaling=length_points,
        robots_scaling=robot_points,
        targets=targets,
        run_kinds=kinds,
    )


def _fmt(value: float | None, digits: int = 1) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def format_report(report: BenchReport) -> str:
    """The report as readable tables (medians, p90 and p99 in microseconds)."""
    data = report.to_dict()
    m = data["machine"]
    from formation_mpc.experiments.targets import format_targets

    lines = [
        f"machine: {m['cpu']}, {m['nproc']} cores, Python {m['python']}, numpy {m['numpy']}, "
        f"daqp {m['daqp']}, numba {m['numba']} (compiled kernels: {m['compiled_kernels']})",
        "",
        *([format_targets(data["targets"]), ""] if data.get("targets") else []),
        "paper scenarios (dense backend, fast path; times in us: median / p90 / p99)",
        f"{'scenario':<16}{'steps':>6}{'rt factor':>11}{'QP':>22}{'robot step':>22}{'sim step':>24}"
        f"{'its':>6}{'margin':>9}{'vs ref':>8}{'vs cvxpy':>10}",
    ]
    for s in data["scenarios"]:
        ref = s["reference_path"]
        ora = s["dense_vs_cvxpy"]
        lines.append(
            f"{s['strategy'] + ' ' + s['path']:<16}{s['steps']:>6}{_fmt(s['realtime_factor']):>10}x"
            f"{_triple(s['qp_us']):>22}{_triple(s['robot_step_us']):>22}{_triple(s['sim_step_us']):>24}"
            f"{_fmt(s['iterations_mean'], 2):>6}{_fmt(s['realtime']['margin_min'], 0):>8}x"
            f"{(_fmt(ref['speedup_robot_step']) + 'x') if ref else 'n/a':>8}"
            f"{(_fmt(ora['speed_ratio'], 0) + 'x') if ora else 'n/a':>10}"
        )
    lines += [
        "",
        "margin: control budget (dt) over the slowest robot's slowest control step;",
        "vs ref: median robot step of the readable reference path over the fast path (same run);",
        "vs cvxpy: median solve time of the CVXPY oracle over DAQP on the same logged problems, interleaved.",
    ]
    checks = [
        (s, s["reference_path"], s["dense_vs_cvxpy"]) for s in data["scenarios"]
    ]
    agree = [
        f"{s['strategy']} {s['path']}: fast vs reference inputs {_sci(r['max_input_diff'] if r else None)}, "
        f"dense vs cvxpy {_sci(o['max_input_diff'] if o else None)}"
        for s, r, o in checks
    ]
    lines += ["", "agreement (largest input difference):", *agree]
    lines += ["", "horizon scaling (dual curved)", _scaling_header("T")]
    lines += [_scaling_row(str(p["horizon"]), p) for p in data["horizon_scaling"]]
    lines += ["", "path length scaling (dual, straight aisle)", _scaling_header("length")]
    lines += [_scaling_row(f"{p['length_m']:g} m", p) for p in data["path_length_scaling"]]
    lines.append(
        f"cost per step, longest over shortest aisle: {_fmt(data['path_length_cost_ratio'], 2)}x"
    )
    if data.get("run_kinds"):
        from formation_mpc.experiments.run_kinds import format_run_kinds

        lines += ["", *format_run_kinds(data["run_kinds"])]
    lines += ["", "team size scaling (dual, grid teams 0.5 m apart, straight)", _scaling_header("robots")]
    lines += [
        _scaling_row(str(p["robots"]), p) + f"   {p['sim_step_per_robot_us']:.0f} us per robot"
        for p in data["robots_scaling"]
    ]
    return "\n".join(lines)


def _triple(stats: dict[str, float]) -> str:
    return f"{stats['median_us']:.1f}/{stats['p90_us']:.1f}/{stats['p99_us']:.1f}"


def _sci(value: float | None) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:.1e}"


def _scaling_header(label: str) -> str:
    return (
        f"{label:>8}{'steps':>7}{'rt factor':>11}{'QP':>22}{'robot step':>22}{'sim step':>24}{'its':>6}"
    )


def _scaling_row(label: str, p: dict[str, Any]) -> str:
    return (
        f"{label:>8}{p['steps']:>7}{_fmt(p['realtime_factor']):>10}x{_triple(p['qp_us']):>22}"
        f"{_triple(p['robot_step_us']):>22}{_triple(p['sim_step_us']):>24}{_fmt(p['iterations_mean'], 2):>6}"
    )
