"""Coordination strategies as leader graphs: who couples to whom, with which weights.

* **single leader** (eq. 16): every robot couples to robot 0 (position and
  heading); robots behind robot 0's row are unlocked by robot 0.
* **dual leader** (eqs. 17-18, generalized): the front row leads, each front
  robot on its own offset path and coupled to its front-row neighbours
  (eq. 18, ``peer_coupling``); every other robot follows the robot ahead of it
  in its column (eq. 17) and is unlocked by it, so none overtakes.
* **hybrid**: the dual graph on straight stretches and the single graph
  through sharp turns (see :mod:`formation_mpc.control.hybrid`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.settings.schema import Settings
from formation_mpc.world.formation import Formation
from formation_mpc.world.memo import pure_cache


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

    def scaled(self, factor: float) -> Coupling:
        """The same coupling with every weight multiplied by ``factor``."""
        return replace(self, w_x=self.w_x * factor, w_y=self.w_y * factor, w_theta=self.w_theta * factor)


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
        """The formation terms in ``robot``'s cost, in the order of :attr:`couplings`."""
        return self._by_robot.get(robot, ())

    @cached_property
    def _by_robot(self) -> dict[int, tuple[Coupling, ...]]:
        """Every robot's couplings, grouped once (a team of n robots asks n times)."""
        groups: dict[int, list[Coupling]] = {}
        for c in self.couplings:
            groups.setdefault(c.robot, []).append(c)
        return {robot: tuple(group) for robot, group in groups.items()}


def _front_to_back(formation: Formation) -> tuple[int, ...]:
    """The robots front row first, then row by row (ties by index)."""
    return _layout(formation.offsets)[2]


@pure_cache(maxsize=8)
def _layout(offsets: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]:
    """The front row (:meth:`Formation.front_row`), the robot ahead of each in its column
    (:meth:`Formation.ahead_in_column`, -1 for none) and the robots from the front row back (ties by
    index) of a formation's offsets (n, 2), m.

    A cache of a pure function (:func:`~formation_mpc.world.memo.pure_cache`) of
    the offsets: every run of a sweep builds its leader graph from the same
    formation.
    """
    formation = Formation(offsets=offsets, side_pairs=())
    ahead = tuple(-1 if (j := formation.ahead_in_column(i)) is None else j for i in range(formation.size))
    order = tuple(sorted(range(formation.size), key=lambda i: (-offsets[i, 0], i)))
    return formation.front_row(), ahead, order


def _ahead(formation: Formation, i: int) -> int | None:
    """:meth:`Formation.ahead_in_column` of robot ``i``, from the formation's :func:`_layout`."""
    j = _layout(formation.offsets)[1][i]
    return None if j < 0 else j


def single_leader(settings: Settings, formation: Formation) -> LeaderGraph:
    """Every robot follows robot 0 (eq. 16, with the heading term).

    With ``strategy.single_graph = "scripts"``, :func:`scripts_single_leader`.
    """
    if settings.strategy.single_graph == "scripts":
        return scripts_single_leader(settings, formation)
    w = settings.weights
    others = [i for i in range(formation.size) if i != 0]
    behind = [i for i in others if formation.offsets[i, 0] < formation.offsets[0, 0] - 1e-6]
    return LeaderGraph(
        name="single",
        couplings=tuple(Coupling(i, 0, w.formation_x, w.formation_y, w.formation_theta) for i in others),
        solve_order=(0, *[i for i in _front_to_back(formation) if i != 0]),
        unlock_leader={i: 0 for i in behind},
        boost_leader={i: 0 for i in others},
    )


def scripts_single_leader(settings: Settings, formation: Formation) -> LeaderGraph:
    """Single-Leader.py's graph: the front row follows robot 0, the rest the robot ahead in their column.

    Single-Leader.py, ``run_formation_simulation``: ``leader_idx = 0 if i in
    [1, 2] else 1`` (robot 3 follows robot 1, not robot 0), and every robot
    but 0 is unlocked by robot 0 (``if i != 0: unlock_limit =
    max(0, target_inds[0] - 4)``), robot 1 beside it included. Each follower
    matches its speed to the robot it follows.
    """
    w = settings.weights
    front = set(_layout(formation.offsets)[0])
    follows = {}
    for i in range(formation.size):
        if i == 0:
            continue
        ahead = None if i in front else _ahead(formation, i)
        follows[i] = 0 if ahead is None else ahead
    order = (0, *[i for i in _front_to_back(formation) if i != 0])
    return LeaderGraph(
        name="single",
        couplings=tuple(
            Coupling(i, j, w.formation_x, w.formation_y, w.formation_theta) for i, j in follows.items()
        ),
        solve_order=order,
        unlock_leader={i: 0 for i in follows},
        boost_leader=dict(follows),
    )


def dual_leader(settings: Settings, formation: Formation) -> LeaderGraph:
    """The front row leads as peers (eq. 18); the rest follow the robot ahead in their column (eq. 17)."""
    w = settings.weights
    coupling = settings.strategy.peer_coupling
    # "scripts": Dual-Leader.py adds every formation entry with tight_weight_x, tight_weight_y and
    # a heading row, the front pair's as the rear robots'
    heading = w.formation_theta if coupling == "scripts" else 0.0
    if coupling == "paper":
        peer_x, peer_y = 0.0, w.formation_y
    elif coupling == "full":
        peer_x, peer_y = w.formation_y, w.formation_y
    else:
        peer_x, peer_y = w.formation_x, w.formation_y
    front, _, order = _layout(formation.offsets)
    couplings = []
    for a, b in zip(front, front[1:], strict=False):
        couplings += [Coupling(a, b, peer_x, peer_y, heading), Coupling(b, a, peer_x, peer_y, heading)]
    follows = {}
    for i in range(formation.size):
        if i in front:
            continue
        leader = _ahead(formation, i)
        if leader is None:  # pragma: no cover - every robot off the front row has one ahead
            raise InputError(f"formation: robot {i} has no robot ahead of it to follow")
        follows[i] = leader
        couplings.append(Coupling(i, leader, w.formation_x, w.formation_y, heading))
    couplings.sort(key=lambda c: (c.robot, c.other))
    return LeaderGraph(
        name="dual",
        couplings=tuple(couplings),
        solve_order=order,
        unlock_leader=dict(follows),
        boost_leader=dict(follows),
    )


def make_strategy(settings: Settings, formation: Formation) -> LeaderGraph:
    """The leader graph named by ``settings.strategy.name`` (hybrid starts as dual)."""
    name = settings.strategy.name
    if name == "single":
        return single_leader(settings, formation)
    if name in ("dual", "hybrid"):
        graph = dual_leader(settings, formation)
        return replace(graph, name=name)
    raise InputError(f"strategy.name: unknown strategy {name!r}")
