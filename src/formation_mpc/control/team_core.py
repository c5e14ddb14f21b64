"""The team's planning on the compiled core: static data packed once per run, one call per step.

:class:`TeamCore` packs what :func:`formation_mpc.control.team_step.team_step`
reads (every robot's track, the settings, the weights and bounds, the leader
links, the QP buffers) when a run starts, and at each step hands it the
measured states and the shared predictions. It plans exactly what
:meth:`TeamPlanner.plan` plans robot by robot with the readable functions
(tests check both at every step); the planner uses it when every robot is an
MPC robot on the dense backend.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from formation_mpc.control.layout import term_rows
from formation_mpc.control.separation import ACTIVATION_M, SEPARATION_L1, SEPARATION_QUADRATIC
from formation_mpc.core.separation_kernel import MAX_NEIGHBOURS

if TYPE_CHECKING:
    from formation_mpc.control.team import TeamPlan, TeamPlanner


class TeamCore:
    """The compiled team step of one run.

    Parameters
    ----------
    planner : TeamPlanner
        The run's planner: scenario, controllers (their backends provide the
        QP buffers) and the packed term-builder data.
    """

    def __init__(self, planner: TeamPlanner) -> None:
        from formation_mpc.control.team_step import team_buffers, team_step
        from formation_mpc.core.model_kernels import input_jacobian
        from formation_mpc.core.sim_kernels import plan_totals

        self._team_step = team_step
        self._totals = plan_totals
        self.planner = planner
        sc = planner.scenario
        s = planner.settings
        n = sc.formation.size
        horizon = s.mpc.horizon
        packs = planner._track_packs
        lengths = np.array([p[0].size for p in packs])
        self.track_ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        columns = [np.concatenate([p[r] for p in packs]) for r in range(5)]  # x, y, yaw, speed, speed cap
        self.tracks = np.ascontiguousarray(np.vstack(columns))
        params = np.zeros((n, 12))
        for i, c in enumerate(planner.controllers):
            b = c.bounds
            params[i] = (*c.r, *c.rd, b.a_max, b.omega_max, b.v_min, b.v_max, b.domega_step_max,
                         SEPARATION_L1, SEPARATION_QUADRATIC, s.mpc.dt)
        self.params = params
        self.loop = (float(s.mpc.dt), int(s.mpc.max_iterations), float(s.mpc.du_tolerance))
        self.is_user = np.zeros(n, dtype=np.bool_)
        self.is_user[list(planner.user)] = True
        """The robots a user controller drives (the team step's ``static[10]``)."""
        self.user_seconds = np.zeros(n)
        """Each user-driven robot's step time this control step (s), which :meth:`plan` logs."""
        reach = 2.0 * max(abs(s.limits.v_max), abs(s.limits.v_min)) * horizon * s.mpc.dt
        self.separation = np.array([float(s.safety.avoidance), planner.min_distance_m, ACTIVATION_M,
                                    planner.min_distance_m + ACTIVATION_M + reach])
        self.in_row = np.zeros(n, dtype=np.int64)
        self.has_plan = np.zeros(n, dtype=np.bool_)
        self.B = input_jacobian(horizon, s.mpc.dt)
        most = max(len(planner.couplings_of(i)) for i in range(n)) if n else 0
        if planner.hybrid is not None:  # while the modes blend, a robot has both graphs' couplings
            graphs = (planner.dual_graph, planner.single_graph)
            most = max(most, *(sum(len(g.couplings_of(i)) for g in graphs) for i in range(n)))
        self._team_buffers = team_buffers
        self._size_buffers(most)
        self._couplings: tuple | None = None
        self._static: tuple | None = None
        if sorted(planner.graph.solve_order) != list(range(n)):  # (plan() writes every robot's entries)
            raise ValueError(f"the solve order {planner.graph.solve_order} is not every robot once")
        self._failures = np.zeros(n, dtype=np.int64)  # written for every robot at every step
        self._fallback = np.zeros(n, dtype=np.int64)

    def _size_buffers(self, most: int) -> None:
        """The QP and team-step buffers for up to ``most`` couplings per robot (the compiled step
        writes into them unchecked, so they are sized for every coupling table it is handed)."""
        s = self.planner.settings
        backend = self.planner.controllers[0].backend
        self.ws, self.daqp = backend.buffers_for(s.mpc.horizon, term_rows(most), MAX_NEIGHBOURS)
        self.buffers = self._team_buffers(self.planner.scenario.formation.size, s.mpc.horizon, most)
        self.most_couplings = most

    def _links(self) -> tuple:
        """Unlock and boost leaders of the graph in force, as arrays (-1: none)."""
        p = self.planner
        n = p.scenario.formation.size
        unlock = np.full(n, -1, dtype=np.int64)
        gap = np.zeros(n)
        boost = np.full(n, -1, dtype=np.int64)
        offset = np.zeros((n, 2))
        for i in range(n):
            lead = p.graph.unlock_leader.get(i)
            if lead is not None:
                unlock[i], gap[i] = lead, p.unlock_gap(i, lead)
            b = p.graph.boost_leader.get(i)
            if b is not None:
                boost[i], offset[i] = b, p.scenario.formation.relative_offset(i, b)
        return unlock, gap, boost, offset, p._last_index.astype(np.int64)

    def _coupling_table(self) -> tuple:
        """Every robot's couplings as one table (rebuilt each step in a hybrid run, else once)."""
        if self._couplings is not None and self.planner.hybrid is None:
            return self._couplings
        p = self.planner
        n = p.scenario.formation.size
        parts = [p._couplings_as_arrays(i) for i in range(n)]
        ptr = np.concatenate([[0], np.cumsum([a[0].size for a in parts])]).astype(np.int64)
        table = (
            ptr,
            np.concatenate([a[0] for a in parts]).astype(np.int64),
            np.ascontiguousarray(np.concatenate([a[1] for a in parts]).reshape(-1, 2)),
            np.ascontiguousarray(np.concatenate([a[2] for a in parts]).reshape(-1, 3)),
            self._links(),
            np.asarray(p.graph.solve_order, dtype=np.int64),
        )
        self._couplings = table
        return table

    def arguments(self, measured: np.ndarray, u_prev: np.ndarray, out: TeamPlan) -> tuple:
        """The six arguments of :func:`~formation_mpc.control.team_step.team_step` planning into ``out``.

        ``measured`` (n, 4) and ``u_prev`` (n, 2) are handed on as they are
        (C-contiguous float64, read when the team step runs); ``out``'s arrays,
        the planner's shared predictions and this core's buffers are written
        by it. The last two entries of the ``out`` tuple are this core's
        per-robot failures and fallback kinds, which
        :func:`~formation_mpc.core.sim_kernels.plan_totals` folds into ``out``.
        """
        p = self.planner
        blend = None if p.hybrid is None else p.hybrid.blend  # the coupling table follows the blend alone
        if self._static is None or self._static[0] != blend:
            ptr, other, rel, weights, links, order = self._coupling_table()
            most = int(np.max(np.diff(ptr))) if ptr.size > 1 else 0
            if most > self.most_couplings:
                self._size_buffers(most)
            pack = p._track_packs[0]
            static = (self.tracks, self.track_ptr, pack[5], pack[6], p._terms_settings, self.params,
                      self.loop, order, links, self.separation, self.is_user)
            self._static = (blend, static, (ptr, other, rel, weights),
                            (self.B, self.ws.buffers(), self.daqp.as_tuple(), self.buffers))
        _, static, couplings, qp = self._static
        team = (measured, u_prev, p.nearest, self.in_row, self.has_plan)
        sh = p.shared
        return (
            static, couplings, team, (sh.predictions, sh.indices, sh.plans),
            (out.inputs, out.references, out.predictions, out.iterations, self._failures, self._fallback), qp,
        )

    def plan(self, measured: np.ndarray, u_prev: np.ndarray, out: TeamPlan) -> None:
        """Plan every robot into ``out`` from the measured states (n, 4) and last inputs (n, 2).

        Every array entry of ``out`` is written (a user-driven robot's input, reference and
        prediction are its step's, which the caller wrote in ``out`` before: see
        :meth:`TeamPlanner.plan`); its QP times and failures are added to. The team step's time is
        shared among the MPC robots; a user-driven robot's is its own step's (:attr:`user_seconds`).
        """
        start = time.perf_counter()
        args = self.arguments(np.ascontiguousarray(measured, dtype=float),
                              np.ascontiguousarray(u_prev, dtype=float), out)
        self._team_step(*args)
        elapsed = time.perf_counter() - start
        is_user = self.is_user
        planned = measured.shape[0] - int(np.count_nonzero(is_user))
        # one call for the team: its time shared evenly
        total, failed = self._totals((out.iterations, self._failures, self._fallback, out.fallbacks,
                                      out.step_times_s), elapsed / max(planned, 1))
        if planned < is_user.size:
            out.step_times_s[is_user] = self.user_seconds[is_user]
        if total:
            out.qp_times_s.extend([elapsed / total] * total)
        out.qp_failures += failed
