"""One episode of a formation run in which some robots take their input from outside.

The common engine of the PettingZoo and Gymnasium environments: it builds the
scenario, puts an :class:`ActionSlot` (a :class:`~formation_mpc.control.protocol.Controller`)
on each agent's robot, steps :class:`~formation_mpc.sim.simulation.Simulation`
and computes observations and rewards (:mod:`formation_mpc.envs.observation`).
No reinforcement-learning library is needed here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from formation_mpc.envs.observation import (
    RewardWeights,
    advance_nearest,
    robot_observation,
    robot_rewards,
)
from formation_mpc.errors import InputError


class ActionSlot:
    """A controller that returns the action last put in it (``[a, omega]``)."""

    def __init__(self) -> None:
        self.action = np.zeros(2)

    def act(self, observation: Any) -> np.ndarray:  # noqa: ARG002 - the protocol's signature
        """The stored action."""
        return self.action


def make_scenario(
    strategy: str, path: str | np.ndarray, settings: Any = None, overrides: list[str] | None = None
) -> Any:
    """The scenario of an environment, from the same inputs as :func:`formation_mpc.simulate`."""
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.world.scenarios import build_scenario

    if settings is None:
        settings = resolve_settings(strategy, None, overrides)
    return build_scenario(settings, path)


class Episode:
    """A simulation whose ``robots`` act on the actions given to :meth:`step`.

    Parameters
    ----------
    scenario : Scenario
        Paths, formation, strategy and settings.
    robots : sequence of int
        The robots driven from outside; the others run the MPC.
    duration_s : float, optional
        Cap on simulated time (s): the episode is truncated there.
    weights : RewardWeights
        The reward's weights.
    """

    def __init__(
        self, scenario: Any, robots: Sequence[int], duration_s: float | None, weights: RewardWeights
    ) -> None:
        from formation_mpc.sim.simulation import Simulation

        n = scenario.formation.size
        robots = [int(r) for r in robots]
        bad = [r for r in robots if not 0 <= r < n]
        if bad or not robots or len(set(robots)) != len(robots):
            raise InputError(f"robots: expected distinct robot indices from 0 to {n - 1}, got {robots}")
        self.scenario, self.robots, self.weights = scenario, robots, weights
        self.slots = {r: ActionSlot() for r in robots}
        self.sim = Simulation(scenario, duration_s=duration_s, controllers=self.slots)
        lim = scenario.settings.limits
        self.action_high = np.array([lim.a_max, lim.omega_max])
        self.reset(None)

    def reset(self, seed: int | None) -> None:
        """Back to ``t = 0`` with the generator seeded by ``seed``."""
        team = self.sim.reset(seed)
        self.seed = seed
        self.states = team.states
        self.inputs = np.zeros_like(team.inputs)
        self.nearest = advance_nearest(self.scenario, self.states, np.zeros(len(self.states), dtype=int))
        self.contact = np.zeros(len(self.states), dtype=bool)

    def observation(self, robot: int) -> np.ndarray:
        """Robot ``robot``'s observation now."""
        return robot_observation(self.scenario, self.states, self.inputs, self.nearest, robot)

    def step(self, actions: dict[int, np.ndarray]) -> np.ndarray:
        """Apply each agent robot's action for one step; returns every robot's reward (n,)."""
        for robot, slot in self.slots.items():
            action = np.asarray(actions.get(robot, np.zeros(2)), dtype=float).reshape(-1)
            if action.shape != (2,) or not np.all(np.isfinite(action)):
                raise InputError(
                    f"action of robot {robot}: expected two finite numbers [a, omega], got {action}"
                )
            slot.action = np.clip(action, -self.action_high, self.action_high)
        team = self.sim.step()
        before = self.nearest
        self.states, self.inputs = team.states, team.inputs
        self.nearest = advance_nearest(self.scenario, self.states, before)
        rewards, self.contact = robot_rewards(
            self.scenario, self.states, self.inputs, before, self.nearest, self.weights
        )
        return rewards

    @property
    def terminated(self) -> bool:
        """The episode ended for good: goal, aborted, or two footprints touching (a collision)."""
        return bool(np.any(self.contact)) or self.sim.outcome in ("goal", "aborted", "collision")

    @property
    def truncated(self) -> bool:
        """The episode hit its time cap."""
        return not self.terminated and self.sim.outcome == "timeout"

    def info(self) -> dict[str, Any]:
        """Time, outcome (``"collision"`` on contact) and the team's largest side-pair deviation."""
        from formation_mpc.sim.metrics import formation_deviation

        outcome = "collision" if np.any(self.contact) else self.sim.outcome
        deviation = float(np.max(formation_deviation(self.states[None, :, :2], self.scenario.formation)))
        return {"t": self.sim.t, "outcome": outcome, "formation_deviation_max_m": deviation}

    def result(self) -> Any:
        """The episode so far as a :class:`~formation_mpc.api.RunResult`: save it, view it, plot it."""
        from formation_mpc.api import RunResult
        from formation_mpc.sim.metrics import run_metrics

        log = self.sim.log()
        metrics = run_metrics(log, self.scenario, self.sim.backend_name)
        metrics["seed"] = self.seed
        return RunResult(self.scenario, log, metrics, self.sim.backend_name)
