"""Where a robot's compiled control step goes: each compiled piece timed in compiled loops.

Runs dual curved (or ``--strategy``/``--path``) at each horizon, records the
arguments of every :func:`formation_mpc.control.team_step.team_step` call and the
QPs a readable run solves, then times, per robot and step (CPU time, medians
over the logged inputs):

* ``terms``: the reference and cost rows (``team_step._robot_terms``);
* ``separation``: the separation rows (``fill_separation``);
* ``rollout+linearize``: one rollout and one linearization (in one pass, as the core takes them,
  ``rollout_linearize_into``, where the tree has it);
* ``condense``: ``condense_qp`` on the logged QPs;
* ``daqp``: DAQP's C solve alone on the condensed QPs, as the core solves them
  (in a set-up workspace, rows that cannot bind left out; the floor), and
  ``1-shot``: the same QPs through ``daqp_quadprog``, which sets up and frees a
  workspace per call, timed alternately with it;
* ``team_step / robot``: the whole compiled team step replayed on the logged
  arguments, over the number of robots.

The timing loops count no references (numba's ``_nrt=False``, as the core's per-robot loop
and ``iterate`` run) where they allocate nothing: a loop that counts them adds the atomic
reference counting of every array of its tuples to each repetition (about 0.2 us of a T = 5
condensing), which the core does not pay.

Usage::

    PYTHONPATH=src python benchmarks/kernel_profile.py [--horizons 5 10 20 40] [--robots grid:25x40:0.5]
"""

from __future__ import annotations

import argparse
import copy
import time

import numba
import numpy as np
from compare_before_after import copy_step_arguments
from numba.core.options import DefaultOptions

from formation_mpc.control import team_step as team_step_module
from formation_mpc.core import daqp_c, model_kernels
from formation_mpc.core.condense_kernels import condense_qp
from formation_mpc.core.model_kernels import linearize_into, rollout_into
from formation_mpc.core.separation_kernel import fill_separation
from formation_mpc.qp.condense import DenseWorkspace, kernel_dynamics, kernel_params, kernel_terms
from formation_mpc.qp.dense import DaqpBuffers
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario

_robot_terms = team_step_module._robot_terms
_rollout_linearize = getattr(model_kernels, "rollout_linearize_into", None)
# not cached: a cached caller would keep stale copies of the kernels it calls
_borrowing = numba.njit(_nrt=False) if hasattr(DefaultOptions, "_nrt") else numba.njit
scratch_for = team_step_module.scratch_for
OWN = team_step_module.OWN
try:
    from formation_mpc.core.qp_kernel import drop_rows_that_cannot_bind as drop_rows
except ImportError:  # a tree before the rows that cannot bind were dropped
    drop_rows = None
try:
    from formation_mpc.core.separation_kernel import neighbour_grid

    GRID = True
except ImportError:
    GRID = False
    neighbour_grid = None


@_borrowing
def _repeat_terms_into(reps: int, static: tuple, couplings: tuple, team: tuple, shared: tuple,
                       scratch: tuple) -> None:
    order = static[7]
    for _ in range(reps):
        for oi in range(order.shape[0]):
            _robot_terms(order[oi], static, couplings, team, shared, scratch)


@numba.njit  # not cached: a cached caller would keep stale copies of the kernels it calls
def _repeat_terms(reps: int, static: tuple, couplings: tuple, team: tuple, shared: tuple) -> None:
    order = static[7]
    c_ptr = couplings[0]
    most = 0
    for i in range(order.shape[0]):
        most = max(most, c_ptr[i + 1] - c_ptr[i])
    scratch = scratch_for(shared[1].shape[1], OWN + 3 * most, most)
    _repeat_terms_into(reps, static, couplings, team, shared, scratch)


@numba.njit  # not cached: a cached caller would keep stale copies of the kernels it calls
def _repeat_separation(reps: int, order: np.ndarray, measured: np.ndarray, preds: np.ndarray,
                       sep: np.ndarray) -> None:
    for _ in range(reps):
        if GRID:
            grid = neighbour_grid(measured, sep[2])
            for oi in range(order.shape[0]):
                fill_separation(order[oi], measured, preds, sep, grid)
        else:  # a tree before the neighbour grid
            for oi in range(order.shape[0]):
                fill_separation(order[oi], measured, preds, sep)


if _rollout_linearize is not None:
    @_borrowing
    def _repeat_model(reps: int, x0: np.ndarray, u: np.ndarray, dt: float, x_bar: np.ndarray, A: np.ndarray,
                      C: np.ndarray) -> None:
        for _ in range(reps):
            _rollout_linearize(x0, u, dt, x_bar, A, C)
else:  # a tree before the one-pass kernel
    @_borrowing
    def _repeat_model(reps: int, x0: np.ndarray, u: np.ndarray, dt: float, x_bar: np.ndarray, A: np.ndarray,
                      C: np.ndarray) -> None:
        for _ in range(reps):
            rollout_into(x0, u, dt, x_bar)
            linearize_into(x_bar, dt, A, C)


@_borrowing
def _repeat_condense(reps: int, dyn: tuple, terms: tuple, params: np.ndarray, ws: tuple) -> None:
    for _ in range(reps):
        condense_qp(dyn, terms, params, ws)


@_borrowing
def _repeat_quadprog(reps: int, qp: tuple, sizes: tuple, raw: tuple) -> None:
    for _ in range(reps):
        daqp_c.quadprog(qp, sizes, raw)


if hasattr(daqp_c, "solve_reusing"):
    @_borrowing
    def _repeat_reusing(reps: int, qp: tuple, sizes: tuple, raw: tuple, work: np.ndarray) -> None:
        for _ in range(reps):
            daqp_c.solve_reusing(qp, sizes, raw, work)


def _cpu_per_call(kernel, args: tuple, reps: int) -> float:  # noqa: ANN001
    """CPU seconds per repetition of ``kernel(reps, *args)`` (after one warm call)."""
    kernel(1, *args)
    t = time.process_time()
    kernel(reps, *args)
    return (time.process_time() - t) / reps


def record(strategy: str, path: str, overrides: list[str], duration_s: float | None) -> tuple[list, int]:
    """The arguments of every team-step call of one run (deep copies), and the team size."""
    calls = []
    real = team_step_module.team_step

    def recording(*args):  # noqa: ANN002, ANN202
        calls.append(copy_step_arguments(args))
        return real(*args)

    team_step_module.team_step = recording
    try:
        scenario = build_scenario(resolve_settings(strategy, None, overrides), path)
        sim = Simulation(scenario, duration_s=duration_s)
        sim.compiled_loop = False  # every team-step call from Python, so that it is recorded
        sim.run()
    finally:
        team_step_module.team_step = real
    return calls, len(sim.controllers)


def logged_problems(strategy: str, path: str, overrides: list[str], samples: int) -> tuple[list, int]:
    """Up to about ``samples`` QPs a readable run of the scenario solves, and how many it solved."""
    sim = Simulation(build_scenario(resolve_settings(strategy, None, overrides), path))
    for c in sim.controllers:
        c.keep_problems = True
    sim.run()
    problems = [p for c in sim.controllers for p in c.problems]
    return problems[:: max(1, len(problems) // samples)], len(problems)


def replay_team_step(calls: list, repeats: int) -> float:
    """Median CPU seconds of one team-step call, replayed on fresh copies of the logged arguments."""
    step = team_step_module.team_step
    times = []
    for _ in range(repeats):
        for args in calls:
            fresh = copy_step_arguments(args)
            t = time.process_time_ns()
            step(*fresh)
            times.append((time.process_time_ns() - t) * 1e-9)
    return float(np.median(times))


def piece_times(calls: list, problems: list, reps: int) -> dict[str, float]:
    """Per-robot CPU seconds of each compiled piece (medians over logged inputs)."""
    n = calls[0][2][0].shape[0]
    out: dict[str, list[float]] = {"terms": [], "separation": [], "rollout+linearize": [], "condense": [],
                                   "daqp": [], "daqp_quadprog": []}
    for args in calls[:: max(1, len(calls) // 20)]:
        static, couplings, team, shared = copy.deepcopy(args[:4])
        out["terms"].append(_cpu_per_call(_repeat_terms, (static, couplings, team, shared), reps) / n)
        if static[9][0] > 0.0:
            sep_args = (static[7], team[0], shared[0], static[9][1:])
            out["separation"].append(_cpu_per_call(_repeat_separation, sep_args, reps) / n)
    for p in problems:
        dyn, terms, params = kernel_dynamics(p), kernel_terms(p), kernel_params(p)
        T = p.horizon
        x_bar, A, C = np.empty((T + 1, 4)), np.empty((T, 4, 4)), np.empty((T, 4))
        u = np.zeros((T, 2))
        out["rollout+linearize"].append(
            _cpu_per_call(_repeat_model, (dyn[3], u, 0.05, x_bar, A, C), reps * 4))
        ws = DenseWorkspace.for_sizes(T, terms[1].shape[1], terms[5].shape[1])
        buffers = ws.buffers()
        out["condense"].append(_cpu_per_call(_repeat_condense, (dyn, terms, params, buffers), reps))
        n_var, m_g, _ = condense_qp(dyn, terms, params, buffers)
        if drop_rows is not None:  # as the core's solve_qp does
            m_g = drop_rows((ws.A_g, ws.upper, ws.lower), n_var, m_g)
        daqp = DaqpBuffers.for_workspace(ws, 1e-9, 1000)
        sense, x, lam, prob, res, sett = daqp.as_tuple()[:6]
        qp = (ws.H, ws.f, ws.A_g, ws.upper, ws.lower, sense, x, lam)
        sizes = (n_var, n_var + m_g, n_var)
        if hasattr(daqp, "work"):  # the core solves in a set-up workspace
            args = (qp, sizes, (prob, res, sett), daqp.work)
            out["daqp"].append(_cpu_per_call(_repeat_reusing, args, reps))
            out["daqp_quadprog"].append(_cpu_per_call(_repeat_quadprog, args[:3], reps))
        else:
            out["daqp"].append(_cpu_per_call(_repeat_quadprog, (qp, sizes, (prob, res, sett)), reps))
    return {k: float(np.median(v)) if v else 0.0 for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--strategy", default="dual")
    parser.add_argument("--path", default="curved")
    parser.add_argument("--horizons", type=int, nargs="*", default=[5, 10, 20, 40])
    parser.add_argument("--reps", type=int, default=200)
    parser.add_argument("--set", action="append", default=[], dest="overrides")
    parser.add_argument("--duration", type=float, default=None)
    ns = parser.parse_args()
    print(f"{ns.strategy} {ns.path} {ns.overrides}: microseconds per robot step (CPU, medians)")
    head = (f"{'T':>3} {'terms':>7} {'sep':>6} {'roll+lin':>9} {'cond':>7} {'daqp':>6} {'1-shot':>7}"
            f" {'QPs':>5} {'sum':>7}")
    print(head + f" {'team_step/robot':>16}")
    for T in ns.horizons:
        overrides = [*ns.overrides, f"mpc.horizon={T}"]
        calls, n = record(ns.strategy, ns.path, overrides, ns.duration)
        problems, solved = logged_problems(ns.strategy, ns.path, overrides, 40) if n <= 16 else ([], 0)
        qps = solved / max(1, n * len(calls))
        reps = max(5, ns.reps // max(1, T // 5) // max(1, n // 4))
        pieces = piece_times(calls, problems, reps)
        step = replay_team_step(calls, 1 if n > 16 else 3) / n
        us = {k: v * 1e6 for k, v in pieces.items()}
        total = us["terms"] + us["separation"] + qps * (us["rollout+linearize"] + us["condense"] + us["daqp"])
        print(f"{T:>3} {us['terms']:>7.2f} {us['separation']:>6.2f} {us['rollout+linearize']:>9.2f} "
              f"{us['condense']:>7.2f} {us['daqp']:>6.2f} {us['daqp_quadprog']:>7.2f} {qps:>5.2f}"
              f" {total:>7.2f} {step * 1e6:>16.2f}")


if __name__ == "__main__":
    main()
