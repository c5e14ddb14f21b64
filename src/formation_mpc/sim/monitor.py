"""The team monitor: contacts, formation breaks and robot faults, checked every step.

What ends a run early (first match wins; every one brakes the whole team and
the run then runs on until every robot is at rest):

* contact: two footprints overlap (true states): outcome ``collision``;
* squeeze: a pair's surfaces closer than ``faults.squeeze_clearance_m``;
* stretch: a pair, sides and diagonals, further than
  ``faults.break_tolerance_m`` beyond its nominal distance;
* fault: a robot's measured speed fell short of what it predicted for itself
  (its measured speed plus the acceleration it applied, times ``dt``) by more
  than ``faults.gap_speed_mps`` summed over ``faults.gap_window_s``. A robot
  that stopped or slowed without planning to shows here within a few steps,
  long before a pair has stretched. Measurement noise on the speed cancels in
  the sum (consecutive noise terms telescope), so the sum sees only the
  speed the robot lost.

The last three end ``aborted``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.core.sim_kernels import add_gap, expect_speeds, team_scan
from formation_mpc.sim.contacts import contact_text
from formation_mpc.sim.pair_chunks import all_pair_index
from formation_mpc.world.formation import Formation


@dataclass(frozen=True)
class Event:
    """Why a run ends early: ``outcome`` (``"aborted"`` or ``"collision"``) and a one-line ``reason``."""

    outcome: str
    reason: str


class TeamMonitor:
    """Watches a team for contacts, squeezes, stretches and faults.

    Parameters
    ----------
    formation : Formation
        Nominal offsets (all pairs are watched).
    radii : ndarray, shape (n,)
        Body radii (m).
    faults : FaultSettings
        Tolerances.
    dt : float
        Step (s).
    """

    def __init__(self, formation: Formation, radii: np.ndarray, faults, dt: float) -> None:
        # every pair (i < j) in the order of formation.all_pairs, as arrays (a 1000-robot team has 499500)
        self._i, self._j = all_pair_index(formation.size)  # shared, read-only
        gap = formation.offsets[self._i] - formation.offsets[self._j]
        self.nominal = np.hypot(gap[:, 0], gap[:, 1])  # formation.nominal_distance of each pair
        # contact_distances(radii)[i, j] of each pair, without the (n, n) table: r_i + r_j + 0.0
        radii = np.asarray(radii, dtype=float)
        self.touch = radii[self._i] + radii[self._j] + 0.0
        self.faults = faults
        self.dt = dt
        window = max(1, int(round(faults.gap_window_s / dt)))
        self._gaps = np.zeros((window, formation.size))
        self._expected_v = np.zeros(formation.size)  # the speeds predicted at the last step (m/s)
        self.book = np.zeros(2, dtype=np.int64)  # [steps observed, expecting a measurement]
        self._pairs = (self._i, self._j, np.ascontiguousarray(self.touch, dtype=float), self.nominal)
        # what the compiled loop step reads and writes (core.sim_kernels.watch_and_move)
        self.watch = (*self._pairs, self._gaps, self._expected_v)

    @property
    def _count(self) -> int:
        """Steps observed so far."""
        return int(self.book[0])

    @property
    def _expecting(self) -> bool:
        """True when :meth:`expect` ran since the last :meth:`observe`."""
        return bool(self.book[1])

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        """The watched pairs ``(i, j)``, ``i < j``, as :attr:`Formation.all_pairs` lists them."""
        return tuple(zip(self._i.tolist(), self._j.tolist(), strict=True))

    def _pair(self, p: int) -> tuple[int, int]:
        """The robots of pair ``p``."""
        return int(self._i[p]), int(self._j[p])

    def expect(self, measured: np.ndarray, applied: np.ndarray) -> None:
        """Record each robot's own one-step speed prediction: measured speed + applied ``a dt``."""
        expect_speeds(self._expected_v, measured, applied, self.dt)
        self.book[1] = 1

    def observe(self, measured: np.ndarray) -> None:
        """Add the gap between the speed each robot predicted and the one now measured."""
        book = self.book
        if not book[1]:
            return
        add_gap(self._gaps, book[0] % self._gaps.shape[0], self._expected_v, measured)
        book[0] += 1
        book[1] = 0

    def scan(self, state: np.ndarray) -> tuple[int, float, int, float, int, float, float]:
        """What the checks read off ``state`` (n, 4): see :func:`~formation_mpc.core.sim_kernels.team_scan`.

        ``(p_clear, clearance, p_stretch, stretch, robot, lost, speed)``: the
        closest pair's index in :attr:`pairs` and its clearance (m), the most
        stretched pair and its stretch (m), the robot that lost the most speed
        over the window and that loss (m/s), and the largest ``|v|`` (m/s).
        """
        return team_scan(np.ascontiguousarray(state, dtype=float), *self._pairs, self._gaps)

    def contact(self, state: np.ndarray, t: float, scan: tuple | None = None) -> Event | None:
        """A ``collision`` event when two bodies overlap in ``state`` (n, 4) at time ``t`` (s).

        ``scan``: :meth:`scan` of ``state`` when the caller already has it.
        """
        p, clear = (scan or self.scan(state))[:2]
        if clear >= 0.0:
            return None
        return Event(
            "collision", contact_text(self._pair(p), t, float(-clear), state) + "; all robots braked"
        )

    def check(
        self, state: np.ndarray, t: float, contacts: bool = True, scan: tuple | None = None
    ) -> Event | None:
        """The first event of the module docstring's list in ``state`` (n, 4) at ``t`` (s), or None.

        ``contacts=False`` skips contacts and squeezes (a run that goes on
        through them); ``scan``: :meth:`scan` of ``state`` when the caller
        already has it.
        """
        fa = self.faults
        p, clear, q, stretch, r, lost, _speed = scan or self.scan(state)
        if not contacts:
            clear = np.inf
        if clear < 0.0:
            return Event(
                "collision", contact_text(self._pair(p), t, float(-clear), state) + "; all robots braked"
            )
        if clear < fa.squeeze_clearance_m:
            i, j = self._pair(p)
            return Event(
                "aborted",
                f"squeeze: robots {i}-{j} {clear:.3f} m apart surface to surface at t = {t:.2f} s "
                f"(tolerance {fa.squeeze_clearance_m:.2f} m); all robots braked",
            )
        if fa.break_tolerance_m > 0 and stretch > fa.break_tolerance_m:
            i, j = self._pair(q)
            return Event(
                "aborted",
                f"formation break: robots {i}-{j} {stretch:.2f} m from their {self.nominal[q]:.2f} m "
                f"at t = {t:.2f} s (tolerance {fa.break_tolerance_m:.2f} m); all robots braked",
            )
        if fa.gap_speed_mps > 0 and self._count and lost > fa.gap_speed_mps:
            return Event(
                "aborted",
                f"fault: robot {r} lost {lost:.2f} m/s more than it predicted over "
                f"{self._gaps.shape[0] * self.dt:.2f} s, at t = {t:.2f} s (tolerance "
                f"{fa.gap_speed_mps:.2f} m/s); all robots braked",
            )
        return None
