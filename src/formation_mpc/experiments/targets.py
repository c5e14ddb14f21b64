"""The speed targets of the compiled core, each measured the same way every time.

Every figure is a median of repeated runs in this process, on one core, warm
(kernels compiled or loaded first). Times are CPU time of this process
(``time.process_time``), which a shared machine disturbs far less than wall
time; the wall-clock figure is recorded beside it.

* real-time factor: simulated time over the time of ``simulate()`` (the whole
  API call: settings, scenario, simulation, metrics) or of ``Simulation.run``;
* per-robot step: the team's compiled step over the number of robots, median
  over the six paper scenarios;
* one QP: ``DenseBackend.solve`` on QPs logged from dual curved (condensing and
  DAQP, called from Python); the floor: the core's compiled solve alone on the
  same condensed QPs (``core/qp_kernel.solve_condensed``: DAQP's C setup and
  solve, or for QPs of 21 variables and more the least-distance form built in
  compiled code and DAQP's C solve on it), replayed in order in a compiled loop,
  mean per QP;
* distance to the floor: per-robot step over (mean QPs per robot step x floor);
* the ceiling at each horizon: simulated time over the core's compiled solves of
  every QP of the run alone (replayed the same way), the real-time factor a run
  solving the same QPs the same way cannot pass; with DAQP's own setup for every
  QP beside it;
* sweep throughput: the six paper runs through ``simulate()``, runs per CPU second;
* fixed cost of a run: the CPU time of ``simulate()`` apart from
  ``Simulation.run`` (settings, scenario, the simulation's construction,
  metrics), per paper scenario.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from formation_mpc.settings.schema import resolve_settings
from formation_mpc.world.scenarios import PAPER_PATHS, build_scenario


@dataclass
class Target:
    """One target of the compiled core: what was measured against what was asked."""

    name: str
    measured: float
    goal: float
    unit: str
    higher_is_better: bool = True

    @property
    def met(self) -> bool:
        """True when the measured figure reaches the goal."""
        return self.measured >= self.goal if self.higher_is_better else self.measured <= self.goal

    def to_dict(self) -> dict[str, Any]:
        """The JSON record."""
        return {**asdict(self), "met": self.met}


def _cpu(call: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    """Median CPU and wall seconds of ``call`` over ``repeats`` runs, and its last result."""
    cpu, wall = [], []
    result = None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        result = call()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return float(np.median(cpu)), float(np.median(wall)), result


def realtime_factor(
    strategy: str,
    path: str,
    overrides: list[str],
    repeats: int,
    through_api: bool,
    duration_s: float | None = None,
) -> dict[str, float]:
    """Real-time factor of one run through ``simulate()`` or ``Simulation.run`` (CPU and wall)."""
    from formation_mpc.api import simulate
    from formation_mpc.sim.simulation import Simulation

    if through_api:

        def call() -> Any:
            return simulate(strategy=strategy, path=path, overrides=overrides, duration_s=duration_s).log
    else:
        scenario = build_scenario(resolve_settings(strategy, None, overrides), path)

        def call() -> Any:
            return Simulation(scenario, duration_s=duration_s).run()

    call()  # warm
    cpu, wall, log = _cpu(call, repeats)
    sim_s = log.steps * float(log.t[1] - log.t[0]) if log.steps else 0.0
    return {
        "sim_time_s": sim_s,
        "cpu_s": cpu,
        "wall_s": wall,
        "rtf_cpu": sim_s / cpu,
        "rtf_wall": sim_s / wall,
        "per_robot_step_us": float(np.median(log.step_times_s)) * 1e6,
        "outcome": log.outcome,
    }


def _logged_qps(horizon: int) -> tuple[list, Any]:
    """Every QP a run of dual curved at ``horizon`` solves (robot by robot, problems kept), and its log."""
    from formation_mpc.sim.simulation import Simulation

    sim = Simulation(build_scenario(resolve_settings("dual", None, [f"mpc.horizon={horizon}"]), "curved"))
    for c in sim.controllers:
        c.keep_problems = True
    log = sim.run()
    return [p for c in sim.controllers for p in c.problems], log


def condensed_qps(problems: list) -> tuple[tuple, np.ndarray]:
    """``problems`` condensed as the core condenses them (the rows that cannot bind dropped), in order:
    ``(H, f, A, upper, lower)`` as numba typed lists, and the sizes ``(n, m_g)`` of each (int64)."""
    import numba

    from formation_mpc.core.condense_kernels import condense_qp
    from formation_mpc.core.qp_kernel import drop_rows_that_cannot_bind
    from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms

    arrays: list[list[np.ndarray]] = [[], [], [], [], []]
    sizes = np.zeros((len(problems), 2), dtype=np.int64)
    for k, p in enumerate(problems):
        terms = kernel_terms(p)
        ws = DenseWorkspace.for_sizes(p.horizon, terms[1].shape[1], terms[5].shape[1])
        n, m_g, _ = condense_qp(kernel_dynamics(p), terms, kernel_params(p), ws.buffers())
        m_g = drop_rows_that_cannot_bind((ws.A_g, ws.upper, ws.lower), n, m_g, p.horizon)
        parts = (ws.H[: n * n], ws.f[:n], ws.A_g[: max(1, m_g * n)], ws.upper[: n + m_g], ws.lower[: n + m_g])
        for store, part in zip(arrays, parts, strict=True):
            store.append(part.copy())
        sizes[k] = n, m_g
    return tuple(numba.typed.List(a) for a in arrays), sizes


def solver_buffers(sizes: np.ndarray, least_distance_from: int | None = None) -> Any:
    """:class:`~formation_mpc.qp.dense.DaqpBuffers` for the largest of ``sizes`` (:func:`condensed_qps`)."""
    from types import SimpleNamespace

    from formation_mpc.qp.dense import DaqpBuffers

    n, m = int(sizes[:, 0].max()), int((sizes[:, 0] + sizes[:, 1]).max())
    shape = SimpleNamespace(f=np.zeros(n), upper=np.zeros(m))
    return DaqpBuffers.for_workspace(shape, 1e-9, 1000, least_distance_from=least_distance_from)


def replay_seconds(qps: tuple, buffers: Any, passes: int) -> tuple[list[float], np.ndarray]:
    """Seconds of each of ``passes`` passes of the core's solve
    (:func:`~formation_mpc.core.qp_kernel.solve_condensed`) over ``qps`` (:func:`condensed_qps`) in
    order, in one set of ``buffers`` (each QP warm-started from the one before, as in the run), timed
    inside the compiled loop; and the last pass's solutions (one row per QP).

    The clock is read in the compiled loop (:func:`~formation_mpc.core.clock.now_s`, ``time.perf_counter``'s),
    so no call from Python is counted. A first pass, not counted, compiles and warms.
    """
    from formation_mpc.core.clock import clock_buffer, now_s
    from formation_mpc.core.jit import njit
    from formation_mpc.core.qp_kernel import solve_condensed

    @njit
    def replay(data: tuple, sizes: np.ndarray, solver: tuple, out: np.ndarray, clock: np.ndarray) -> float:
        sense, x, lam = solver[0], solver[1], solver[2]
        start = now_s(clock)
        for k in range(sizes.shape[0]):
            n, m_g = sizes[k, 0], sizes[k, 1]
            qp = (data[0][k], data[1][k], data[2][k], data[3][k], data[4][k], sense, x, lam)
            solve_condensed(qp, (n, m_g), solver)
            for i in range(n):
                out[k, i] = x[i]
        return now_s(clock) - start

    data, sizes = qps
    clock = clock_buffer()
    solutions = np.zeros((sizes.shape[0], int(sizes[:, 0].max())))
    seconds = [replay(data, sizes, buffers.as_tuple(), solutions, clock) for _ in range(passes + 1)]
    return seconds[1:], solutions


def qp_floor(samples: int = 200) -> dict[str, float]:
    """One QP through ``DenseBackend.solve``, and the core's compiled solve alone, on dual curved's QPs."""
    from formation_mpc.qp.dense import DenseBackend

    problems, log = _logged_qps(5)
    sampled = problems[:: max(1, len(problems) // samples)]
    backend = DenseBackend()
    solve_s = []
    for p in sampled:
        backend.solve(p)
        t = time.process_time()
        for _ in range(20):
            backend.solve(p)
        solve_s.append((time.process_time() - t) / 20)
    qps = condensed_qps(problems)
    passes, _ = replay_seconds(qps, solver_buffers(qps[1]), 5)
    return {
        "qp_us": float(np.median(solve_s)) * 1e6,
        "daqp_c_floor_us": float(np.median(passes)) / len(problems) * 1e6,
        "qps_per_robot_step": float(np.mean(log.iterations)),
        "problems": len(problems),
    }


def horizon_ceiling(horizon: int, reps: int = 3) -> dict[str, float]:
    """The real-time factor dual curved at ``horizon`` could reach if only the QP solves cost time.

    Every QP of the run is replayed, in order, through the core's compiled solve alone
    (:func:`replay_seconds`: the least-distance form and DAQP's C solve on it, or DAQP's own
    setup and solve for small QPs; the best of ``reps`` passes); the ceiling is the simulated
    time over one pass, an upper bound on the real-time factor of the run, which solves the
    same QPs the same way. ``daqp_own_us_per_qp`` is the same replay with every QP through
    DAQP's own setup and solve.
    """
    problems, log = _logged_qps(horizon)
    qps = condensed_qps(problems)
    solver_s = min(replay_seconds(qps, solver_buffers(qps[1]), reps)[0])
    own_s = min(replay_seconds(qps, solver_buffers(qps[1], int(qps[1][:, 0].max()) + 1), reps)[0])
    robots = log.inputs.shape[1]
    sim_s = log.steps * float(log.t[1] - log.t[0])
    return {
        "ceiling_rtf": sim_s / solver_s if solver_s > 0 else float("inf"),
        "daqp_c_us_per_step": solver_s / log.steps * 1e6,
        "daqp_c_us_per_qp": solver_s / max(1, len(problems)) * 1e6,
        "daqp_own_us_per_qp": own_s / max(1, len(problems)) * 1e6,
        "qps_per_robot_step": len(problems) / max(1, log.steps * robots),
    }


def fixed_cost(repeats: int) -> dict[str, float]:
    """CPU time (ms) of ``simulate()`` apart from ``Simulation.run`` on each of the six paper scenarios.

    Settings, scenario, the simulation's construction, metrics and result
    (:func:`~formation_mpc.api.prepare_simulation` and
    :func:`~formation_mpc.api.run_result`), median over ``repeats`` warm calls.
    """
    from formation_mpc.api import prepare_simulation, run_result

    out = {}
    for strategy in ("single", "dual"):
        for path in PAPER_PATHS:
            costs = []
            for _ in range(repeats + 1):  # the first one warms
                t0 = time.process_time()
                sim = prepare_simulation(strategy=strategy, path=path)
                t1 = time.process_time()
                log = sim.run()
                t2 = time.process_time()
                run_result(sim, log, strategy)
                costs.append(t1 - t0 + time.process_time() - t2)
            out[f"{strategy} {path}"] = float(np.median(costs[1:])) * 1e3
    return out


def sweep_throughput(repeats: int) -> float:
    """Runs per CPU second of the paper grid (2 strategies x 3 paths) through ``simulate()``."""
    from formation_mpc.api import simulate

    def grid() -> None:
        for strategy in ("single", "dual"):
            for path in PAPER_PATHS:
                simulate(strategy=strategy, path=path)

    grid()
    cpu, _wall, _ = _cpu(grid, repeats)
    return 6.0 / cpu


def measure_targets(quick: bool = False, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every figure of the targets table, and the targets themselves.

    Returns
    -------
    dict
        ``targets`` (list of :class:`Target` records), ``dual_curved``,
        ``horizons``, ``robots``, ``paper_robot_step_us``, ``qp`` and ``sweep_runs_per_s``.
    """
    say = progress or (lambda _m: None)
    repeats = 1 if quick else 5
    say("targets: dual curved through simulate() and Simulation.run")
    api = realtime_factor("dual", "curved", [], repeats, through_api=True)
    run = realtime_factor("dual", "curved", [], repeats, through_api=False)
    say("targets: per-robot step on the paper scenarios")
    steps = [
        realtime_factor(s, p, [], 1, through_api=False)["per_robot_step_us"]
        for s in ("single", "dual")
        for p in PAPER_PATHS
    ]
    say("targets: horizons")
    horizons = {}
    for T in (5, 10) if quick else (5, 10, 20, 40):
        horizons[T] = realtime_factor(
            "dual", "curved", [f"mpc.horizon={T}"], max(1, repeats // 2), through_api=True
        )
    say("targets: what the QP solves alone leave at each horizon")
    ceilings = {T: horizon_ceiling(T, 1 if quick else 3) for T in horizons}
    say("targets: team size on a straight aisle")
    robots = {}
    teams = {4: "square", 16: "grid:4x4:0.5", 100: "grid:10x10:0.5", 1000: "grid:25x40:0.5"}
    for n, shape in teams.items():
        if quick and n > 16:
            continue
        robots[n] = realtime_factor(
            "dual",
            "straight",
            [f'formation.shape="{shape}"'],
            1,
            through_api=False,
            duration_s=0.5 if n >= 1000 else 3.0,
        )
    say("targets: one QP and the DAQP floor")
    qp = qp_floor(40 if quick else 200)
    say("targets: sweep of the paper grid, and the fixed cost of a run")
    sweep = sweep_throughput(1 if quick else 3)
    fixed = fixed_cost(1 if quick else 5)
    paper_step = float(np.median(steps))
    targets = [
        Target("dual curved through simulate()", api["rtf_cpu"], 1000.0, "x real time"),
        Target("per-robot control step (paper scenarios)", paper_step, 8.0, "us", higher_is_better=False),
        Target("horizon 10, dual curved", horizons[10]["rtf_cpu"], 500.0, "x real time"),
    ]
    if 20 in horizons:
        targets.append(Target("horizon 20, dual curved", horizons[20]["rtf_cpu"], 150.0, "x real time"))
    if 1000 in robots:
        targets.append(
            Target("1000 robots, grid on a straight aisle", robots[1000]["rtf_cpu"], 1.0, "x real time")
        )
    targets.append(Target("sweep of the paper grid", sweep, 50.0, "runs/s/core"))
    return {
        "targets": [t.to_dict() for t in targets],
        "dual_curved": {"simulate": api, "simulation_run": run},
        "paper_robot_step_us": steps,
        "horizons": {str(k): v for k, v in horizons.items()},
        "horizon_ceilings": {str(k): v for k, v in ceilings.items()},
        "robots": {str(k): v for k, v in robots.items()},
        "qp": {**qp, "distance_to_floor": paper_step / (qp["qps_per_robot_step"] * qp["daqp_c_floor_us"])},
        "sweep_runs_per_s": sweep,
        "fixed_cost_ms": fixed,
    }


def format_targets(data: dict[str, Any]) -> str:
    """The targets table and the figures behind it, as text."""
    lines = [
        "targets (CPU time of this process, medians, one core)",
        f"{'target':<44}{'measured':>12}{'goal':>10}  unit          met",
    ]
    for t in data["targets"]:
        op = ">=" if t["higher_is_better"] else "<="
        lines.append(
            f"{t['name']:<44}{t['measured']:>12.1f}{op:>4}{t['goal']:>6g}  {t['unit']:<13} "
            f"{'yes' if t['met'] else 'NO'}"
        )
    d = data["dual_curved"]
    lines.append(
        f"dual curved: simulate() {d['simulate']['rtf_cpu']:.0f}x (wall {d['simulate']['rtf_wall']:.0f}x), "
        f"Simulation.run {d['simulation_run']['rtf_cpu']:.0f}x (wall {d['simulation_run']['rtf_wall']:.0f}x)"
    )
    lines.append(
        "horizons (simulate()): "
        + ", ".join(f"T={k}: {v['rtf_cpu']:.0f}x" for k, v in data["horizons"].items())
    )
    ceilings = data.get("horizon_ceilings")
    if ceilings:
        lines.append(
            "the QP solves alone (ceiling: simulated time over their sum; per QP, DAQP's own setup for all): "
            + ", ".join(
                f"T={k}: {v['ceiling_rtf']:.0f}x ({v['daqp_c_us_per_qp']:.1f} us/QP"
                + (f"; DAQP's own {v['daqp_own_us_per_qp']:.1f})" if "daqp_own_us_per_qp" in v else ")")
                for k, v in ceilings.items()
            )
        )
    lines.append(
        "robots (Simulation.run, straight aisle): "
        + ", ".join(
            f"{k}: {v['rtf_cpu']:.1f}x ({v['per_robot_step_us']:.0f} us/robot)"
            for k, v in data["robots"].items()
        )
    )
    q = data["qp"]
    lines.append(
        f"one QP: {q['qp_us']:.1f} us through DenseBackend.solve; "
        f"the compiled solve alone {q['daqp_c_floor_us']:.2f} us; "
        f"{q['qps_per_robot_step']:.2f} QPs per robot step; "
        f"per-robot step {q['distance_to_floor']:.1f}x the floor"
    )
    fixed = data.get("fixed_cost_ms")
    if fixed:
        each = ", ".join(f"{k} {v:.2f}" for k, v in fixed.items())
        lines.append(
            f"fixed cost of simulate() (all but Simulation.run, CPU): median "
            f"{np.median(list(fixed.values())):.2f} ms over the paper scenarios ({each})"
        )
    return "\n".join(lines)
