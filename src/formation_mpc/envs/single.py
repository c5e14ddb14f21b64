"""A Gymnasium environment: one robot of a formation is the agent, the others run the MPC.

Observation, action and reward: :mod:`formation_mpc.envs.observation` (the
agent robot's). The episode terminates at the goal, on an aborted run or on
a contact between two footprints, and is truncated at the time cap.

Example
-------
>>> from formation_mpc.envs import FormationEnv                   # doctest: +SKIP
>>> env = FormationEnv(strategy="dual", path="straight", robot=2)  # doctest: +SKIP
>>> observation, info = env.reset(seed=0)                         # doctest: +SKIP
>>> observation, reward, terminated, truncated, info = env.step(env.action_space.sample())  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # pragma: no cover - the rl extra is missing
    raise ImportError(
        'formation_mpc.envs needs the rl extra: pip install "formation-mpc[rl]" (gymnasium, pettingzoo)'
    ) from exc

from formation_mpc.envs.episode import Episode, make_scenario
from formation_mpc.envs.observation import RewardWeights, observation_size


class FormationEnv(gymnasium.Env):
    """One robot inside an MPC formation as a Gymnasium agent.

    Parameters
    ----------
    strategy : str
        The formation's strategy (the other robots' MPC).
    path : str or ndarray
        Built-in path name, waypoint CSV file or waypoints (n, 2) in m.
    robot : int
        The agent's robot (default 2: the rear-left robot of the square, a
        follower inside the formation).
    settings, overrides, duration_s, weights
        As for :class:`~formation_mpc.envs.multi.FormationParallelEnv`.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        strategy: str = "dual",
        path: str | np.ndarray = "straight",
        robot: int = 2,
        settings: Any = None,
        overrides: list[str] | None = None,
        duration_s: float | None = None,
        weights: RewardWeights | None = None,
    ) -> None:
        super().__init__()
        scenario = make_scenario(strategy, path, settings, overrides)
        self.episode = Episode(scenario, [robot], duration_s, weights or RewardWeights())
        self.robot = int(robot)
        self.render_mode = None
        high = self.episode.action_high.astype(np.float32)
        self.action_space = spaces.Box(-high, high, dtype=np.float32)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(observation_size(scenario.formation.size),), dtype=np.float32
        )

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` seeds the run's noise and the action space's sampling."""
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        self.episode.reset(seed)
        return self.episode.observation(self.robot), self.episode.info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The agent's ``[a, omega]`` for one control step."""
        rewards = self.episode.step({self.robot: action})
        return (
            self.episode.observation(self.robot), float(rewards[self.robot]),
            self.episode.terminated, self.episode.truncated, self.episode.info(),
        )


ENV_ID = "formation_mpc/Formation-v0"
if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="formation_mpc.envs.single:FormationEnv")
