"""The team's planning at one control step: every robot's references, cost rows and plan.

Robots are solved in the strategy's order (leaders first). A robot reads the
latest prediction of each robot it couples to: this step's when that robot
was already solved, else last step's shifted by one (DESIGN section 3). A robot
may be driven by a user's own :class:`~formation_mpc.control.protocol.Controller`
instead of the MPC; its shared prediction is then the rollout of its input
held over the horizon.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from formation_mpc.control.controller import RobotController
from formation_mpc.control.fidelity_terms import _prediction_of, core_supports_terms, readable_robot_terms
from formation_mpc.control.hybrid import HybridState, blended_couplings, curvature_ahead
from formation_mpc.control.hybrid import update as hybrid_update
from formation_mpc.control.layout import term_rows
from formation_mpc.control.protocol import Controller, Observation, clip_input
from formation_mpc.control.reference import progress_index
from formation_mpc.control.separation import ACTIVATION_M, candidate_pairs, separation_rows
from formation_mpc.core.model_kernels import rollout_into
from formation_mpc.core.separation_kernel import MAX_NEIGHBOURS
from formation_mpc.errors import InputError
from formation_mpc.qp import Backend, StateInequalities, StateTerms
from formation_mpc.settings.schema import Settings
from formation_mpc.world.model import rollouts_at_rest, step
from formation_mpc.world.scenarios import Scenario
from formation_mpc.world.strategies import dual_leader, single_leader


@dataclass
class SharedPlans:
    """Latest prediction and reference samples of every robot within a step.

    Attributes
    ----------
    predictions : ndarray, shape (n, T + 1, 4)
        Each robot's predicted states.
    indices : ndarray of int, shape (n, T)
        Each robot's reference samples on its own path.
    plans : ndarray, shape (n, T, 2)
        Each robot's planned inputs.
    """

    predictions: np.ndarray
    indices: np.ndarray
    plans: np.ndarray


@dataclass
class TeamPlan:
    """What one control step of the whole team produced.

    Attributes
    ----------
    inputs : ndarray, shape (n, 2)
        First planned input of every robot ``[a, omega]``.
    references : ndarray, shape (n, 4)
        First reference state of every robot.
    predictions : ndarray, shape (n, T + 1, 4)
        Every robot's predicted trajectory.
    step_times_s : ndarray, shape (n,)
        Wall time of each robot's control step (s).
    iterations : ndarray of int, shape (n,)
        QP solves per robot.
    fallbacks : ndarray of bool, shape (n,)
        True where a robot used a fallback plan.
    qp_times_s : list of float
        Time of every QP solve (s).
    qp_failures : int
        QP solves that failed.
    """

    inputs: np.ndarray
    references: np.ndarray
    predictions: np.ndarray
    step_times_s: np.ndarray
    iterations: np.ndarray
    fallbacks: np.ndarray
    qp_times_s: list[float]
    qp_failures: int

    @classmethod
    def empty(cls, n: int, horizon: int) -> TeamPlan:
        """Zeros for a team of ``n`` robots (a step in which nobody planned)."""
        return cls(
            inputs=np.zeros((n, 2)), references=np.zeros((n, 4)), predictions=np.zeros((n, horizon + 1, 4)),
            step_times_s=np.zeros(n), iterations=np.zeros(n, dtype=int), fallbacks=np.zeros(n, dtype=bool),
            qp_times_s=[], qp_failures=0,
        )

    def clear(self) -> None:
        """Set every entry to zero (no QP times, no failures), in place."""
        for a in (self.inputs, self.references, self.predictions, self.step_times_s, self.iterations,
                  self.fallbacks):
            a[...] = 0
        self.qp_times_s.clear()
        self.qp_failures = 0


def _robot_settings(settings: Settings, i: int) -> Settings:
    """Robot ``i``'s own settings: the run's, with ``faults.slow_v_max`` as the slow robot's ``v_max``."""
    if i != settings.faults.slow_robot:
        return settings
    return replace(settings, limits=replace(settings.limits, v_max=settings.faults.slow_v_max))


class TeamPlanner:
    """Every robot's controller, the shared predictions and the strategy graph in force.

    Parameters
    ----------
    scenario : Scenario
        Paths, formation, strategy and settings.
    backends : list of Backend
        One solver backend per robot.
    controllers : mapping of int to Controller, optional
        Robots driven by a user's controller instead of the MPC.
    initial_states : ndarray, shape (n, 4)
        Start states (the shared predictions start as rollouts at rest from them).
    """

    def __init__(
        self,
        scenario: Scenario,
        backends: list[Backend],
        initial_states: np.ndarray,
        controllers: Mapping[int, Controller] | None = None,
    ) -> None:
        self.scenario = scenario
        s = scenario.settings
        self.settings = s
        n = scenario.formation.size
        self.user = dict(controllers or {})
        for i, obj in self.user.items():
            if not (isinstance(i, (int, np.integer)) and 0 <= i < n):
                raise InputError(f"controllers: robot {i!r} does not exist in a team of {n} (0..{n - 1})")
            if not callable(getattr(obj, "act", None)):
                raise InputError(f"controllers: robot {i}'s controller has no act(observation) method")
        self.controllers = [RobotController(_robot_settings(s, i), b) for i, b in enumerate(backends)]
        for b in backends:  # a backend that warm-starts its QPs starts this run cold (reused by reset)
            start_run = getattr(b, "start_run", None)
            if start_run is not None:
                start_run()
        # hybrid: both graphs, blended by the mode state
        self.graph = scenario.strategy
        self.hybrid: HybridState | None = None
        self._mode_lookahead: tuple | None = None  # what a hybrid mode update reads (mode_lookahead)
        if s.strategy.name == "hybrid":
            self.dual_graph = dual_leader(s, scenario.formation)
            self.single_graph = single_leader(s, scenario.formation)
            self.hybrid = HybridState()
        # the compiled term builder follows the backends (the readable one is the oracle of the tests)
        self.fast_terms = all(bool(getattr(b, "compiled", False)) for b in backends)
        if self.fast_terms:
            from formation_mpc.control.team_step import scratch_for
            from formation_mpc.control.terms_kernel import fill_terms

            self._fill_terms = fill_terms
            self._term_buffers = scratch_for  # the team step's own buffers, (terms, couplings)
            self._no_match = np.zeros((s.mpc.horizon, 2))
            self._pack_terms_static()
        self._last_index = np.array([tr.last_index for tr in scenario.tracks])
        self._coupling_arrays: dict[int, tuple] = {}
        self._q = np.asarray(s.weights.q, dtype=float)
        self._qf = np.asarray(s.weights.qf, dtype=float)
        self._row_spacing = scenario.formation.row_spacing
        self.nearest = np.zeros(n, dtype=int)
        self.measured = np.array(initial_states, dtype=float)
        self._neighbours: list[np.ndarray] | None = None
        self.use_core: bool | None = None
        self.core = None
        horizon = s.mpc.horizon
        self.shared = SharedPlans(
            predictions=rollouts_at_rest(self.measured, horizon, s.mpc.dt),
            indices=np.zeros((n, horizon), dtype=int),
            plans=np.zeros((n, horizon, 2)),
        )

    @property
    def mode(self) -> str:
        """The strategy graph in force (``"single"`` or ``"dual"``)."""
        return self.graph.name if self.hybrid is None else self.hybrid.mode

    @property
    def blend(self) -> float:
        """Weight of the single-leader graph now (0 to 1)."""
        return float(self.graph.name == "single") if self.hybrid is None else self.hybrid.blend

    def unlock_gap(self, robot: int, leader: int) -> float:
        """Gap (m) between ``leader``'s progress and the furthest reference ``robot`` may see.

        ``strategy.unlock_gap_m`` for a robot one row behind its leader, one row
        spacing more for each further row.
        """
        along = self.scenario.formation.offsets[:, 0]
        return self.settings.strategy.unlock_gap_m + float(along[leader] - along[robot]) - self._row_spacing

    def couplings_of(self, i: int) -> tuple:
        """Robot ``i``'s formation terms now (blended between graphs in a hybrid run)."""
        if self.hybrid is None:
            return self.graph.couplings_of(i)
        return blended_couplings(self.dual_graph, self.single_graph, self.hybrid.blend, i)

    def mode_lookahead(self) -> tuple[np.ndarray, np.ndarray, int]:
        """What a hybrid mode update reads: the centerline's curvature (N,) (1/m), the front row's
        robots (int64) and the look-ahead (samples) (built once)."""
        if self._mode_lookahead is None:
            sc, s = self.scenario, self.settings
            self._mode_lookahead = (
                np.ascontiguousarray(sc.centerline.curvature, dtype=float),
                np.array(sc.formation.front_row(), dtype=np.int64),
                int(round(s.strategy.hybrid_lookahead_m / s.path.ds)),
            )
        return self._mode_lookahead

    def update_mode(self) -> None:
        """Hybrid: read the curvature ahead of the front row and switch or blend."""
        if self.hybrid is None:
            return
        s = self.settings
        curvature, front, ahead = self.mode_lookahead()
        index = int(max(self.nearest[i] for i in front))
        kappa = curvature_ahead(curvature, index, ahead)
        self.hybrid = hybrid_update(self.hybrid, kappa, s.strategy, s.mpc.dt)
        self.graph = self.single_graph if self.hybrid.blend >= 0.5 else self.dual_graph

    # -- one robot -------------------------------------------------------------------------

    def robot_terms(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """Cost terms, reference states (T, 4) and reference samples (T,) of robot ``i`` now."""
        if self.fast_terms:
            return self._robot_terms_compiled(i)
        return self.robot_terms_reference(i)

    def _couplings_as_arrays(self, i: int) -> tuple:
        """Robot ``i``'s couplings as arrays: others, their offsets and weights (cached unless hybrid)."""
        cached = self._coupling_arrays.get(i) if self.hybrid is None else None
        if cached is not None:
            return cached
        couplings = self.couplings_of(i)
        others = np.array([c.other for c in couplings], dtype=np.int64)
        offsets = self.scenario.formation.offsets
        rel = (offsets[i] - offsets[others]) if others.size else np.zeros((0, 2))
        w = np.array([[c.w_x, c.w_y, c.w_theta] for c in couplings], dtype=float).reshape(-1, 3)
        arrays = (others, np.ascontiguousarray(rel, dtype=float), w, self._last_index[others])
        if self.hybrid is None:
            self._coupling_arrays[i] = arrays
        return arrays

    def _pack_terms_static(self) -> None:
        """Pack once per run what the compiled term builder reads: every robot's track and the settings."""
        from formation_mpc.control.terms_kernel import pack_settings

        sc = self.scenario
        center = (np.ascontiguousarray(sc.centerline.yaw, dtype=float),
                  np.ascontiguousarray(sc.centerline.curvature, dtype=float))
        self._track_packs = [
            tuple(np.ascontiguousarray(a, dtype=float)
                  for a in (tr.path.x, tr.path.y, tr.path.yaw, tr.speed, tr.speed_cap)) + center
            for tr in sc.tracks
        ]
        self._terms_settings = pack_settings(self.settings)
        self._front = frozenset(sc.formation.front_row())

    def _scripts_links(self, i: int) -> tuple | None:
        """The scripts' per-robot links of robot ``i`` (see :func:`.terms_kernel.fill_terms`)."""
        s = self.settings
        st = s.strategy
        leader = self.graph.unlock_leader.get(i)
        boost_leader = self.graph.boost_leader.get(i)
        scripts_rule = st.unlock_rule == "scripts" and leader is not None
        matching = st.speed_adjust == "matching" and boost_leader is not None
        front = s.speed.leader_floor > 0 and i in self._front
        if not (scripts_rule or matching or front):
            return None
        lead_nearest, norm, behind = -1, 0.0, False
        if scripts_rule:
            offsets = self.scenario.formation.offsets
            lead_nearest = int(self.nearest[leader])
            norm = float(np.hypot(*(offsets[i] - offsets.mean(axis=0))))
            behind = bool(offsets[i, 0] < offsets[leader, 0] - 1e-6)
        match_xy = self._no_match
        if matching:
            match_xy = np.ascontiguousarray(_prediction_of(self, i, boost_leader)[1:, :2])
        return (front, lead_nearest, norm, behind, matching, match_xy)

    def _coupled_predictions(self, i: int, others: np.ndarray) -> np.ndarray:
        """The predictions (K, T + 1, 4) robot ``i`` reads of the robots it couples to."""
        if self.settings.strategy.peer_prediction == "shifted":
            return self.shared.predictions[others]
        return np.stack([_prediction_of(self, i, int(o)) for o in others]) if others.size else \
            self.shared.predictions[others]

    def _robot_terms_compiled(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """:meth:`robot_terms_reference` in one compiled kernel (:mod:`.terms_kernel`)."""
        sc = self.scenario
        horizon = self.settings.mpc.horizon
        others, rel, cw, others_last = self._couplings_as_arrays(i)
        m = term_rows(others.size, self.settings)
        out = self._term_buffers(horizon, m, 0)[0]
        leader = self.graph.unlock_leader.get(i)
        boost_leader = self.graph.boost_leader.get(i)
        lead = i if leader is None else leader
        boost = i if boost_leader is None else boost_leader
        nav = (
            int(self.nearest[i]), self.shared.indices[lead], int(self._last_index[lead]),
            self.unlock_gap(i, leader) if leader is not None else 0.0, leader is not None,
            boost_leader is not None, self.measured[boost, :2].copy(), sc.formation.relative_offset(i, boost),
        )
        coupling = (self._coupled_predictions(i, others), self.shared.indices[others], others_last, rel, cw)
        scripts = self._scripts_links(i)
        if scripts is not None and scripts[1] >= 0:  # the scripts' unlock rule replaces the paper's
            nav = (*nav[:4], False, *nav[5:])
        self.nearest[i] = self._fill_terms(
            self.measured[i], self._track_packs[i], nav, coupling, self._terms_settings, out, scripts
        )
        rows, targets, weights, deadband, ref, idx, _path_yaw = out
        terms = StateTerms(rows=rows, targets=targets, weights=weights,
                           deadband=deadband if self.settings.formation.deadband_m > 0 else None)
        return terms, ref, idx

    def robot_terms_reference(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """The readable definition of :meth:`robot_terms`: :func:`.fidelity_terms.readable_robot_terms`."""
        return readable_robot_terms(self, i)

    # -- the team -------------------------------------------------------------------------

    def shift_shared(self) -> None:
        """Move every robot's last prediction on by one step: what others read until it re-plans."""
        last = self.previous_predictions = self.shared.predictions
        ext = step(last[:, -1], self.shared.plans[:, -1], self.settings.mpc.dt)
        self.shared.predictions = np.concatenate([last[:, 1:], ext[:, None, :]], axis=1)

    def plan(
        self,
        measured: np.ndarray,
        u_prev: np.ndarray,
        t: float,
        solve: bool = True,
        out: TeamPlan | None = None,
    ) -> TeamPlan:
        """Plan every robot from the measured states (n, 4) and last applied inputs (n, 2) at ``t`` (s).

        With ``solve=False`` (a braking team) the mode and the shared
        predictions move on, but nobody plans: the plan is all zeros. ``out``:
        a plan to write into, every entry overwritten (a new one by default),
        e.g. the log's own rows (:meth:`~formation_mpc.sim.recorder.Recorder.plan_row`).
        """
        self.measured = measured
        self.update_mode()
        s = self.settings
        if out is None:
            out = TeamPlan.empty(measured.shape[0], s.mpc.horizon)
        if solve and self._use_core():
            assert self.core is not None
            for i in self.user:  # their steps first (they read only the measured states and last inputs),
                # into out, which the team step publishes from in the solve order
                u, _plan, prediction, reference, seconds = self.user_step(i, u_prev, t)
                out.inputs[i], out.references[i], out.predictions[i] = u, reference, prediction
                self.core.user_seconds[i] = seconds
            self.core.plan(measured, u_prev, out)  # writes every entry; shifts the shared predictions
            return out
        out.clear()
        self.shift_shared()
        self._neighbours = self.nearby_robots() if solve and s.safety.avoidance else None
        for i in self.graph.solve_order if solve else ():
            if i in self.user:
                self._plan_user(i, u_prev, t, out)
                continue
            terms, ref, idx = self.robot_terms(i)
            result = self.controllers[i].solve(measured[i], u_prev[i], terms, self.separation(i))
            self.shared.predictions[i] = result.prediction
            self.shared.indices[i] = idx
            self.shared.plans[i] = result.u
            out.inputs[i] = result.u[0]
            out.references[i] = ref[0]
            out.predictions[i] = result.prediction
            out.step_times_s[i] = result.step_time_s
            out.iterations[i] = result.iterations
            out.fallbacks[i] = result.fallback is not None
            out.qp_times_s.extend(result.qp_times_s)
            out.qp_failures += result.qp_failures
        return out

    def _use_core(self) -> bool:
        """Plan on the compiled core: every MPC robot on a compiled backend, no problems kept.

        A robot a user controller drives takes its step in Python first (:meth:`user_step`), which
        the core publishes in the solve order. Decided at the first step and kept for the run (the
        core holds the plans from then on); set :attr:`use_core` to False before the first step to
        plan robot by robot.
        """
        if self.use_core is None:
            controllers = self.controllers
            self.use_core = (
                self.fast_terms and all(c.compiled for c in controllers)
                and core_supports_terms(self.settings)
                and not any(c.keep_problems for c in controllers)
            )
            if self.use_core:
                from formation_mpc.control.team_core import TeamCore

                self.core = TeamCore(self)
        return self.use_core

    @property
    def min_distance_m(self) -> float:
        """Required distance between robot centres: ``2 robot.radius_m + safety.margin_m`` (m)."""
        return 2.0 * self.settings.robot.radius_m + self.settings.safety.margin_m

    def nearby_robots(self) -> list[np.ndarray]:
        """For each robot, the others whose predictions can come within reach this step.

        Two predictions over the horizon move at most ``v_max T dt`` each from the
        measured positions, so robots farther apart than ``d + ACTIVATION_M +
        2 v_max T dt`` never get a separation row.
        """
        s = self.settings
        reach = 2.0 * max(abs(s.limits.v_max), abs(s.limits.v_min)) * s.mpc.horizon * s.mpc.dt
        return candidate_pairs(self.measured[:, :2], self.min_distance_m + ACTIVATION_M + reach)

    def separation(self, i: int) -> StateInequalities | None:
        """Robot ``i``'s separation rows against its nearby neighbours' shared predictions, or None."""
        near = None if self._neighbours is None else self._neighbours[i]
        if near is None or near.size == 0:
            return None
        preds = self.shared.predictions
        gap = np.min(np.hypot(*(preds[near, 1:, :2] - preds[i, None, 1:, :2]).transpose(2, 0, 1)), axis=1)
        close = np.flatnonzero(gap < self.min_distance_m + ACTIVATION_M)
        if close.size == 0:
            return None
        chosen = near[close[np.argsort(gap[close], kind="stable")][:MAX_NEIGHBOURS]]
        return separation_rows(preds[i, 1:, :2], preds[chosen, 1:, :2], self.min_distance_m)

    def user_step(self, i: int, u_prev: np.ndarray, t: float) -> tuple:
        """Robot ``i``'s step from its user controller: ``(u (2,), plan (T, 2), prediction (T + 1, 4),
        reference (4,), seconds)``, its input clipped to the limits, held over the horizon and rolled
        out, the reference at its nearest sample (which :attr:`nearest` takes), and the time it took.

        The controller sees only the measured states and the last inputs, so its step is the same
        whenever it is made in the solve order.
        """
        s = self.settings
        start = time.perf_counter()
        observation = Observation(
            t=t, robot=i, state=self.measured[i].copy(), team_states=self.measured.copy(),
            previous_input=u_prev[i].copy(), dt=s.mpc.dt,
        )
        raw = np.asarray(self.user[i].act(observation), dtype=float).reshape(-1)
        if raw.shape != (2,) or not np.all(np.isfinite(raw)):
            raise InputError(f"controllers: robot {i}'s act() must return two finite numbers [a, omega], "
                             f"got {raw}")
        lim = self.controllers[i].settings.limits
        u = clip_input(raw, u_prev[i], lim.a_max, lim.omega_max, lim.domega_max * s.mpc.dt)
        plan = np.tile(u, (s.mpc.horizon, 1))
        prediction = np.empty((s.mpc.horizon + 1, 4))
        rollout_into(np.ascontiguousarray(self.measured[i], dtype=float), plan, s.mpc.dt, prediction)
        self.nearest[i] = progress_index(
            self.scenario.tracks[i], self.measured[i, :2], int(self.nearest[i]), s.path.search_window
        )
        track = self.scenario.tracks[i]
        j = int(self.nearest[i])
        reference = (track.path.x[j], track.path.y[j], track.path.yaw[j], track.speed[j])
        return u, plan, prediction, reference, time.perf_counter() - start

    def _plan_user(self, i: int, u_prev: np.ndarray, t: float, out: TeamPlan) -> None:
        """Robot ``i``'s step from its user controller (:meth:`user_step`), shared and into ``out``."""
        u, plan, prediction, reference, seconds = self.user_step(i, u_prev, t)
        self.shared.predictions[i] = prediction
        self.shared.indices[i] = self.nearest[i]
        self.shared.plans[i] = plan
        out.inputs[i] = u
        out.references[i] = reference
        out.predictions[i] = prediction
        out.step_times_s[i] = seconds
