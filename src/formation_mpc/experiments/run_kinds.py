"""The speed of each kind of run on dual curved: noise, the estimator, the hybrid mode, a user controller,
the stepping API.

``formation-mpc bench`` reports the real-time factor of each kind next to the
plain run, so a user sees what a feature costs and which path it takes: the
compiled loop (:mod:`formation_mpc.sim.run_kernel`: the steps in one call) or
Python stepping around the compiled team step (a user's ``act`` is Python).
CPU time (``time.process_time``) of ``Simulation.run`` (of ``step()`` until the
end for the stepping API), median over repeats, the kinds alternating so that
they see the same machine load; noise seeded, so every repeat draws the same.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_mpc.settings.schema import resolve_settings
from formation_mpc.world.scenarios import build_scenario

NOISE = ("noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.02",
         "noise.actuation_std=0.04")
"""2 cm and 0.02 rad of measurement noise and 0.04 of actuation noise (the estimator's kind)."""


class _Follow:
    """A user controller for the benchmark: match the other robots' mean speed and heading
    (a = 1.5 dv m/s^2, omega = 2 dtheta rad/s)."""

    def act(self, observation: Any) -> np.ndarray:  # noqa: ANN401 - the Controller protocol's Observation
        others = np.delete(observation.team_states, observation.robot, axis=0)
        _x, _y, theta, v = observation.state
        turn = np.arctan2(np.mean(np.sin(others[:, 2] - theta)), np.mean(np.cos(others[:, 2] - theta)))
        return np.array([1.5 * (np.mean(others[:, 3]) - v), 2.0 * turn])


@dataclass(frozen=True)
class RunKind:
    """One kind of run: its name, strategy, path, overrides, a user-driven robot (-1 none), stepping."""

    name: str
    strategy: str
    path: str
    overrides: tuple[str, ...] = ()
    user_robot: int = -1
    stepped: bool = False


KINDS = (
    RunKind("plain", "dual", "curved"),
    RunKind("measurement noise 1 cm", "dual", "curved", ("noise.measurement_position_std=0.01",)),
    RunKind("[estimator] on, 2 cm noise", "dual", "curved", ("estimator.enabled=true", *NOISE)),
    RunKind("control delay 2 steps", "dual", "curved", ("noise.control_delay_steps=2",)),
    RunKind("hybrid strategy", "hybrid", "curved"),
    # it follows the others' mean speed and heading only, so it falls a few metres behind: the run goes on
    RunKind("a user controller on robot 2", "dual", "straight", ("faults.break_tolerance_m=5",),
            user_robot=2),
    RunKind("stepping API: step() to the end", "dual", "curved", stepped=True),
)
"""The kinds ``bench`` times, the plain run first."""


def _run_once(kind: RunKind, scenario: Any) -> tuple[float, Any, str]:  # noqa: ANN401 - a Scenario
    """CPU seconds of one run of ``kind``, its log, and the path it took (see :func:`_path_of`)."""
    from formation_mpc.sim.simulation import Simulation

    controllers = {kind.user_robot: _Follow()} if kind.user_robot >= 0 else None
    sim = Simulation(scenario, seed=7, controllers=controllers)
    start = time.process_time()
    if kind.stepped:
        while not sim.done:
            sim.step()
        log = sim.log()
    else:
        log = sim.run()
    return time.process_time() - start, log, _path_of(sim, kind.stepped)


def _path_of(sim: Any, stepped: bool) -> str:  # noqa: ANN401 - a Simulation
    """Which code ran ``sim``'s steps."""
    if sim._plain is not None:
        return "compiled loop, a call per step" if stepped else "compiled loop"
    return "Python steps, compiled team step" if sim.team.core is not None else "Python steps, robot by robot"


def measure_run_kinds(repeats: int, kinds: tuple[RunKind, ...] = KINDS) -> list[dict[str, Any]]:
    """Each kind's real-time factor (simulated over CPU time, median of ``repeats``), steps, outcome and
    the code that ran its steps."""
    scenarios = [build_scenario(resolve_settings(k.strategy, None, list(k.overrides)), k.path) for k in kinds]
    for kind, scenario in zip(kinds, scenarios, strict=True):  # warm: every kernel compiled or loaded
        _run_once(kind, scenario)
    seconds: list[list[float]] = [[] for _ in kinds]
    last: list[tuple[Any, str]] = [(None, "")] * len(kinds)
    for _ in range(max(1, repeats)):
        for j, (kind, scenario) in enumerate(zip(kinds, scenarios, strict=True)):
            cpu, log, path = _run_once(kind, scenario)
            seconds[j].append(cpu)
            last[j] = (log, path)
    out = []
    for kind, cpu, (log, path) in zip(kinds, seconds, last, strict=True):
        simulated = log.steps * float(log.t[1] - log.t[0]) if log.steps > 1 else 0.0
        median = float(np.median(cpu))
        out.append({
            "kind": kind.name, "strategy": kind.strategy, "path": kind.path,
            "overrides": list(kind.overrides), "steps": int(log.steps), "outcome": str(log.outcome),
            "cpu_s": median,
            "realtime_factor": simulated / median if median > 0 else float("inf"),
            "code": path,
        })
    return out


def format_run_kinds(rows: list[dict[str, Any]]) -> list[str]:
    """The report's table of run kinds."""
    lines = ["run kinds (dual curved unless named; Simulation.run, CPU time, median)",
             f"{'kind':<46}{'steps':>6}{'rt factor':>11}  {'outcome':<9}code"]
    for r in rows:
        plain = (r["strategy"], r["path"]) == ("dual", "curved")
        name = r["kind"] if plain else f"{r['kind']} ({r['strategy']} {r['path']})"
        lines.append(f"{name:<46}{r['steps']:>6}{r['realtime_factor']:>10.0f}x  {r['outcome']:<9}{r['code']}")
    return lines
