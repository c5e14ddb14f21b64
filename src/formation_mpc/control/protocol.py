"""What a user's own controller provides to drive one robot of a formation.

Put any object with an ``act`` method on any robot::

    class Straight:
        def act(self, observation: Observation) -> np.ndarray:
            return np.array([0.2, 0.0])          # [a (m/s^2), omega (rad/s)]

    sim = Simulation(scenario, controllers={2: Straight()})

The simulation calls ``act`` once per control step, in the strategy's solve
order, with that robot's :class:`Observation`. It applies the returned input
for one step ``dt`` like an MPC robot's first input: clipped to
``|a| <= limits.a_max``, ``|omega| <= limits.omega_max`` and
``|omega - omega_prev| <= limits.domega_max * dt`` (the plant's actuator
limits), then through the plant's delay, noise and faults. The MPC robots that
couple to this robot read, as its shared prediction, the rollout of its
returned input held over the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Observation:
    """What a controller sees at one control step.

    Attributes
    ----------
    t : float
        Simulated time (s).
    robot : int
        Index of the robot this controller drives.
    state : ndarray, shape (4,)
        The robot's measured state ``[x, y, theta, v]`` (m, m, rad, m/s),
        measurement noise included.
    team_states : ndarray, shape (n, 4)
        Every robot's measured state (row ``robot`` is ``state``).
    previous_input : ndarray, shape (2,)
        The input ``[a, omega]`` applied at the previous step (m/s^2, rad/s).
    dt : float
        Control step (s).
    """

    t: float
    robot: int
    state: np.ndarray
    team_states: np.ndarray
    previous_input: np.ndarray
    dt: float


@runtime_checkable
class Controller(Protocol):
    """A controller for one robot: ``act(observation) -> [a, omega]``."""

    def act(self, observation: Observation) -> np.ndarray:
        """The input to apply now.

        Parameters
        ----------
        observation : Observation
            The robot's measured state and the team's.

        Returns
        -------
        array_like, shape (2,)
            ``[a, omega]``: acceleration (m/s^2) and yaw rate (rad/s).
        """
        ...


def clip_input(
    u: np.ndarray, u_prev: np.ndarray, a_max: float, omega_max: float, domega_step: float
) -> np.ndarray:
    """``u`` (2,) held inside the input bounds and the yaw-rate change bound of one step.

    Parameters
    ----------
    u, u_prev : ndarray, shape (2,)
        Proposed and previous input ``[a, omega]`` (m/s^2, rad/s).
    a_max, omega_max : float
        Input bounds (m/s^2, rad/s).
    domega_step : float
        Largest yaw-rate change in one step (rad/s).
    """
    a = float(np.clip(u[0], -a_max, a_max))
    omega = float(np.clip(u[1], u_prev[1] - domega_step, u_prev[1] + domega_step))
    return np.array([a, float(np.clip(omega, -omega_max, omega_max))])
