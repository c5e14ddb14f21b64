"""One robot's precomputed reference track: offset path, speed profile, the centerline's heading there."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.world.path import Path


@dataclass(frozen=True)
class RobotTrack:
    """One robot's precomputed reference.

    Attributes
    ----------
    path : Path
        The robot's offset path, ending at its goal sample.
    speed : ndarray, shape (N,)
        Target speed at each sample of ``path`` (m/s).
    center_yaw, center_curvature : ndarray, shape (N,)
        Heading (rad) and signed curvature (1/m) of the centerline at the
        same samples: they orient and relax the formation offsets.
    speed_cap : ndarray, shape (N,)
        Highest target speed, boost included, at each sample (m/s): the speed
        from which the robot can still brake to a stop at its goal.
    goal : ndarray, shape (2,)
        Where the robot should stop (m): the last sample of ``path``.
    """

    path: Path
    speed: np.ndarray
    center_yaw: np.ndarray
    center_curvature: np.ndarray
    speed_cap: np.ndarray

    @property
    def goal(self) -> np.ndarray:
        """Final sample of the robot's path (m)."""
        return np.array([self.path.x[-1], self.path.y[-1]])

    @property
    def last_index(self) -> int:
        """Index of the goal sample."""
        return len(self.path) - 1
