"""Reinforcement-learning environments on the stepping API (the ``rl`` extra).

* :class:`~formation_mpc.envs.multi.FormationParallelEnv`: a PettingZoo
  parallel environment, one agent per robot (all robots, or the ones you
  name; the others keep their MPC);
* :class:`~formation_mpc.envs.single.FormationEnv`: a Gymnasium environment
  in which one robot is the agent and the rest of the formation runs the MPC.

Observation, action and reward are documented in
:mod:`formation_mpc.envs.observation` and ``docs/environments.md``. Needs
``pip install "formation-mpc[rl]"`` (gymnasium, pettingzoo).
"""

from __future__ import annotations

from typing import Any

__all__ = ["FormationEnv", "FormationParallelEnv"]


def __getattr__(name: str) -> Any:
    if name == "FormationParallelEnv":
        from formation_mpc.envs.multi import FormationParallelEnv

        return FormationParallelEnv
    if name == "FormationEnv":
        from formation_mpc.envs.single import FormationEnv

        return FormationEnv
    raise AttributeError(name)
