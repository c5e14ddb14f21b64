"""Coordination strategies as leader graphs: who couples to whom, with which weights."""

from __future__ import annotations

from dataclasses import dataclass

from formation_mpc.config import Settings
from formation_mpc.errors import InputError


@dataclass(frozen=True)
class Coupling:
    """Robot ``robot`` penalizes its deviation from ``other``'s prediction plus the offset.

    Attributes
    ----------
    robot, other : int
        The robot whose cost holds the term, and the robot it couples to.
    w_x, w_y : float
        Weights on the global x and y components of the deviation (1/m^2).
    w_theta : float
        Weight on the heading difference (1/rad^2).
    """

    robot: int
    other: int
    w_x: float
    w_y: float
    w_theta: float = 0.0


@dataclass(frozen=True)
class LeaderGraph:
    """A strategy: couplings, solve order, unlocking and boosting leaders.

    Attributes
    ----------
    name : str
        Strategy name.
    couplings : tuple of Coupling
        Formation terms of every robot.
    solve_order : tuple of int
        Leaders before followers; a robot reads this step's prediction of a
        robot solved before it, else last step's shifted by one.
    unlock_leader : dict
        Rear robot -> the robot whose progress bounds its reference (IV-F).
    boost_leader : dict
        Robot -> the robot it speeds up to catch when it falls behind (IV-E).
    """

    name: str
    couplings: tuple[Coupling, ...]
    solve_order: tuple[int, ...]
    unlock_leader: dict[int, int]
    boost_leader: dict[int, int]

    def couplings_of(self, robot: int) -> tuple[Coupling, ...]:
        """The formation terms in ``robot``'s cost."""
        return tuple(c for c in self.couplings if c.robot == robot)


def single_leader(settings: Settings) -> LeaderGraph:
    """Robots 1-3 follow robot 0 (eq. 16, with the heading term)."""
    w = settings.weights
    return LeaderGraph(
        name="single",
        couplings=tuple(
            Coupling(i, 0, w.formation_x, w.formation_y, w.formation_theta) for i in (1, 2, 3)
        ),
        solve_order=(0, 1, 2, 3),
        unlock_leader={2: 0, 3: 0},
        boost_leader={1: 0, 2: 0, 3: 0},
    )


def dual_leader(settings: Settings) -> LeaderGraph:
    """Robots 0 and 1 lead as peers (eq. 18); 2 follows 0 and 3 follows 1 (eq. 17)."""
    w = settings.weights
    if settings.strategy.peer_coupling == "paper":
        peer_x, peer_y = 0.0, w.formation_y
    else:
        peer_x, peer_y = w.formation_y, w.formation_y
    return LeaderGraph(
        name="dual",
        couplings=(
            Coupling(0, 1, peer_x, peer_y),
            Coupling(1, 0, peer_x, peer_y),
            Coupling(2, 0, w.formation_x, w.formation_y),
            Coupling(3, 1, w.formation_x, w.formation_y),
        ),
        solve_order=(0, 1, 2, 3),
        unlock_leader={2: 0, 3: 1},
        boost_leader={2: 0, 3: 1},
    )


def make_strategy(settings: Settings) -> LeaderGraph:
    """The leader graph named by ``settings.strategy.name``."""
    name = settings.strategy.name
    if name == "single":
        return single_leader(settings)
    if name == "dual":
        return dual_leader(settings)
    raise InputError(f"strategy.name: unknown strategy {name!r}")
