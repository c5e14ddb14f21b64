"""A PettingZoo parallel environment: one agent per robot of a formation.

Agents are named ``robot_0 .. robot_{n-1}``. By default every robot is an
agent; with ``robots=[...]`` only those are, and the others keep their MPC.
Observation, action and reward per agent: :mod:`formation_mpc.envs.observation`.
All agents end together: terminated at the goal, on an aborted run or on a
contact between two footprints; truncated at the time cap.

Example
-------
>>> from formation_mpc.envs import FormationParallelEnv           # doctest: +SKIP
>>> env = FormationParallelEnv(strategy="dual", path="turn")      # doctest: +SKIP
>>> observations, infos = env.reset(seed=0)                       # doctest: +SKIP
>>> actions = {agent: env.action_space(agent).sample() for agent in env.agents}  # doctest: +SKIP
>>> observations, rewards, terminations, truncations, infos = env.step(actions)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:  # pragma: no cover - the rl extra is missing
    raise ImportError(
        'formation_mpc.envs needs the rl extra: pip install "formation-mpc[rl]" (gymnasium, pettingzoo)'
    ) from exc

from formation_mpc.envs.episode import Episode, make_scenario
from formation_mpc.envs.observation import RewardWeights, observation_size


class FormationParallelEnv(ParallelEnv):
    """Robots of a formation as PettingZoo agents (parallel API).

    Parameters
    ----------
    strategy : str
        The formation's strategy (``"single"``, ``"dual"``, ``"hybrid"``): its
        settings, and the MPC of robots that are not agents.
    path : str or ndarray
        Built-in path name, waypoint CSV file or waypoints (n, 2) in m.
    robots : sequence of int, optional
        The robots that are agents (default: all).
    settings : Settings, optional
        Ready settings (instead of ``strategy`` and ``overrides``).
    overrides : list of str, optional
        ``["section.field=value", ...]`` as for :func:`formation_mpc.simulate`.
    duration_s : float, optional
        Episode time cap (s); default ``goal.max_time_s``.
    weights : RewardWeights, optional
        Reward weights.
    """

    metadata = {"name": "formation_mpc_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        strategy: str = "dual",
        path: str | np.ndarray = "straight",
        robots: Sequence[int] | None = None,
        settings: Any = None,
        overrides: list[str] | None = None,
        duration_s: float | None = None,
        weights: RewardWeights | None = None,
    ) -> None:
        scenario = make_scenario(strategy, path, settings, overrides)
        n = scenario.formation.size
        robots = list(range(n)) if robots is None else list(robots)
        self.episode = Episode(scenario, robots, duration_s, weights or RewardWeights())
        self.render_mode = None
        self.possible_agents = [f"robot_{r}" for r in self.episode.robots]
        self.agents: list[str] = []
        self._robot = {f"robot_{r}": r for r in self.episode.robots}
        size = observation_size(n)
        high = self.episode.action_high.astype(np.float32)
        self._observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32) for a in self.possible_agents
        }
        self._action_spaces = {a: spaces.Box(-high, high, dtype=np.float32) for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (see :mod:`formation_mpc.envs.observation`)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """``[a, omega]`` within the acceleration and yaw-rate limits."""
        return self._action_spaces[agent]

    def _observations(self) -> dict[str, np.ndarray]:
        return {a: self.episode.observation(self._robot[a]) for a in self.agents}

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; ``seed`` seeds the run's noise (and the action spaces' sampling)."""
        if seed is not None:
            for k, space in enumerate(self._action_spaces.values()):
                space.seed(seed + k)
        self.episode.reset(seed)
        self.agents = list(self.possible_agents)
        info = self.episode.info()
        return self._observations(), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Every agent's action for one control step; returns observations, rewards, ends, infos."""
        if not self.agents:
            raise RuntimeError("the episode has ended; call reset()")
        rewards = self.episode.step({self._robot[a]: act for a, act in actions.items() if a in self._robot})
        observations = self._observations()
        terminated, truncated = self.episode.terminated, self.episode.truncated
        info = self.episode.info()
        agents = self.agents
        out = (
            observations,
            {a: float(rewards[self._robot[a]]) for a in agents},
            {a: terminated for a in agents},
            {a: truncated for a in agents},
            {a: dict(info) for a in agents},
        )
        if terminated or truncated:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The whole team's true states ``[x, y, theta, v]`` per robot, flattened (float32)."""
        return self.episode.states.astype(np.float32).ravel()

    def render(self) -> None:
        """No live rendering: save the run and use ``formation-mpc view`` (see the docs)."""
        return None

    def close(self) -> None:
        """Nothing to release."""
