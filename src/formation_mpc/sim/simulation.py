"""Algorithm 1: every robot plans, then all advance together; the run is logged.

Within a step, robots are solved in the strategy's order (leaders first). A
robot reads the latest prediction of each robot it couples to: this step's
when that robot was already solved, else last step's shifted by one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from formation_mpc.control.controller import RobotController
from formation_mpc.control.costs import formation_terms, lateral_terms, tracking_terms, velocity_terms
from formation_mpc.control.hybrid import HybridState, blended_couplings, curvature_ahead
from formation_mpc.control.hybrid import update as hybrid_update
from formation_mpc.control.reference import (
    along_track_lag,
    progress_index,
    reference_indices,
    reference_states,
    speed_boost,
    unlock_limits,
)
from formation_mpc.control.strategies import dual_leader, single_leader
from formation_mpc.errors import InputError
from formation_mpc.qp import Backend, StateTerms, make_backend
from formation_mpc.sim.estimator import make_estimator
from formation_mpc.world.formation import path_to_global, relax_offset
from formation_mpc.world.model import rollout, step
from formation_mpc.world.scenarios import Scenario


@dataclass
class RunLog:
    """Everything a run recorded, one entry per control step.

    Attributes
    ----------
    t : ndarray, shape (S + 1,)
        Time of each state (s); ``t[0] = 0``.
    states : ndarray, shape (S + 1, n, 4)
        Robot states ``[x, y, theta, v]`` at each time.
    inputs : ndarray, shape (S, n, 2)
        Applied inputs ``[a, omega]``.
    references : ndarray, shape (S, n, 4)
        First reference state of each robot's horizon.
    predictions : ndarray, shape (S, n, T + 1, 4)
        Each robot's predicted trajectory.
    progress : ndarray, shape (S, n)
        Nearest sample index of each robot on its own path.
    step_times_s : ndarray, shape (S, n)
        Wall time of each robot's control step (s).
    iterations : ndarray, shape (S, n)
        QP solves per robot step.
    fallbacks : ndarray, shape (S, n)
        True where a robot used a fallback plan.
    qp_times_s : ndarray, shape (Q,)
        Time of every QP solve (s).
    qp_failures : int
        QP solves that failed.
    outcome : str
        ``"goal"``, ``"timeout"`` or ``"aborted"``.
    abort_reason : str or None
        Why the run was aborted.
    time_to_goal_s : float or None
        Simulated time when every robot had reached its goal (s).
    wall_time_s : float
        Wall time of the whole simulation (s).
    modes : ndarray, shape (S,)
        Strategy graph in force at each step (``"single"`` or ``"dual"``).
    blend : ndarray, shape (S,)
        Weight of the single-leader graph at each step (0 to 1).
    mode_switches : int
        Number of hybrid mode switches.
    sim_step_times_s : ndarray, shape (S,)
        Wall time of each pass of the loop, the whole team (s).
    """

    t: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    references: np.ndarray
    predictions: np.ndarray
    progress: np.ndarray
    step_times_s: np.ndarray
    iterations: np.ndarray
    fallbacks: np.ndarray
    qp_times_s: np.ndarray
    qp_failures: int
    outcome: str
    abort_reason: str | None
    time_to_goal_s: float | None
    wall_time_s: float
    modes: np.ndarray | None = None
    blend: np.ndarray | None = None
    mode_switches: int = 0
    sim_step_times_s: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return int(self.inputs.shape[0])


@dataclass
class _Shared:
    """Latest prediction and reference samples of every robot within a step."""

    predictions: np.ndarray
    indices: np.ndarray
    plans: np.ndarray


class Simulation:
    """A formation run that can be stepped or run to the end.

    Parameters
    ----------
    scenario : Scenario
        Paths, formation, strategy and settings.
    backend : str
        Solver backend name for every robot (``"dense"`` or ``"cvxpy"``).
    duration_s : float, optional
        Cap on simulated time (s); the run ends as ``timeout`` there.
    backends : list of Backend, optional
        Ready backend instances, one per robot (overrides ``backend``).
    seed : int, optional
        Seed of the run's one random generator (noise); a run is reproducible
        from it.
    """

    def __init__(
        self,
        scenario: Scenario,
        backend: str = "dense",
        duration_s: float | None = None,
        backends: list[Backend] | None = None,
        seed: int | None = None,
    ) -> None:
        self.scenario = scenario
        s = scenario.settings
        self.settings = s
        n = scenario.formation.size
        for name in ("stop_robot", "slow_robot"):
            robot = getattr(s.faults, name)
            if robot >= n:
                raise InputError(f"faults.{name}: robot {robot} does not exist in a team of {n} (0..{n - 1})")
        self.rng = np.random.default_rng(seed)
        backends = backends or [make_backend(backend) for _ in range(n)]
        slow = replace(s, limits=replace(s.limits, v_max=s.faults.slow_v_max))
        self.controllers = [
            RobotController(slow if i == s.faults.slow_robot else s, b) for i, b in enumerate(backends)
        ]
        self.max_time_s = s.goal.max_time_s if duration_s is None else min(duration_s, s.goal.max_time_s)
        noise = s.noise
        self.state = scenario.initial_states.copy()
        self.state[:, :2] += self.rng.normal(0.0, noise.initial_position_std, (n, 2))
        self.state[:, 2] += self.rng.normal(0.0, noise.initial_heading_std, n)
        self.measured = self.state.copy()
        self.estimator = make_estimator(s)  # None unless [estimator] enabled
        # hybrid: both graphs, blended by the mode state
        self.graph = scenario.strategy
        self.hybrid: HybridState | None = None
        if s.strategy.name == "hybrid":
            self.dual_graph = dual_leader(s, scenario.formation)
            self.single_graph = single_leader(s, scenario.formation)
            self.hybrid = HybridState()
        # the compiled term builder follows the controllers (numba present and a fast backend)
        plain = s.formation.deadband_m == 0.0
        self.fast_terms = all(c.fast for c in self.controllers) and plain
        if self.fast_terms:
            from formation_mpc.core.terms_kernel import fill_robot_terms

            self._fill_terms = fill_robot_terms
        self._last_index = np.array([tr.last_index for tr in scenario.tracks])
        self._coupling_arrays: dict[int, tuple] = {}
        self._q = np.asarray(s.weights.q, dtype=float)
        self._qf = np.asarray(s.weights.qf, dtype=float)
        self._row_spacing = scenario.formation.row_spacing
        self.u_prev = np.zeros((n, 2))
        self.nearest = np.zeros(n, dtype=int)
        horizon = s.mpc.horizon
        self.shared = _Shared(
            predictions=np.stack([rollout(x, np.zeros((horizon, 2)), s.mpc.dt) for x in self.state]),
            indices=np.zeros((n, horizon), dtype=int),
            plans=np.zeros((n, horizon, 2)),
        )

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

    def update_mode(self) -> None:
        """Hybrid: read the curvature ahead of the front row and switch or blend."""
        if self.hybrid is None:
            return
        sc = self.scenario
        s = self.settings
        front = sc.formation.front_row()
        index = int(max(self.nearest[i] for i in front))
        ahead = int(round(s.strategy.hybrid_lookahead_m / s.path.ds))
        kappa = curvature_ahead(sc.centerline.curvature, index, ahead)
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

    def _robot_terms_compiled(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """:meth:`robot_terms_reference` in one compiled kernel (:mod:`formation_mpc.core.terms_kernel`)."""
        sc = self.scenario
        s = self.settings
        st = s.strategy
        w = s.weights
        track = sc.tracks[i]
        path = track.path
        horizon = s.mpc.horizon
        others, rel, cw, others_last = self._couplings_as_arrays(i)
        m = 6 + 3 * others.size
        rows = np.empty((horizon, m, 4))
        targets = np.empty((horizon, m))
        weights = np.empty((horizon, m))
        ref = np.empty((horizon, 4))
        idx = np.empty(horizon, dtype=np.int64)
        leader = self.graph.unlock_leader.get(i)
        boost_leader = self.graph.boost_leader.get(i)
        has_boost = boost_leader is not None
        self.nearest[i] = self._fill_terms(
            self.measured[i], path.x, path.y, path.yaw, track.speed, track.speed_cap,
            sc.centerline.yaw, sc.centerline.curvature,
            int(self.nearest[i]), s.path.search_window, s.mpc.dt, s.path.ds,
            st.lookahead_speed == "measured", st.lookahead_max_samples,
            leader is not None,
            self.shared.indices[leader if leader is not None else i],
            int(self._last_index[leader if leader is not None else i]),
            self.unlock_gap(i, leader) if leader is not None else 0.0, st.unlock_curvature_gain,
            has_boost,
            self.measured[boost_leader if has_boost else i, :2],
            sc.formation.relative_offset(i, boost_leader if has_boost else i),
            st.boost_gain, st.boost_cap, s.limits.v_max,
            self._q, self._qf, w.lateral, w.velocity,
            self.shared.predictions[others], self.shared.indices[others], others_last, rel, cw,
            s.formation.relax_sx, s.formation.relax_sy, st.formation_frame == "path",
            rows, targets, weights, ref, idx,
        )
        return StateTerms(rows=rows, targets=targets, weights=weights), ref, idx

    def robot_terms_reference(self, i: int) -> tuple[StateTerms, np.ndarray, np.ndarray]:
        """The readable definition of :meth:`robot_terms`, function by function."""
        sc = self.scenario
        s = self.settings
        st = s.strategy
        track = sc.tracks[i]
        x = self.measured[i]
        self.nearest[i] = progress_index(track, x[:2], int(self.nearest[i]), s.path.search_window)
        nearest = int(self.nearest[i])
        speed = x[3] if st.lookahead_speed == "measured" else track.speed[nearest]
        limit = None
        leader = self.graph.unlock_leader.get(i)
        if leader is not None:
            lead_idx = self.shared.indices[leader]
            limit = unlock_limits(
                lead_idx,
                sc.tracks[leader].center_curvature[np.minimum(lead_idx, sc.tracks[leader].last_index)],
                self.unlock_gap(i, leader),
                st.unlock_curvature_gain,
                s.path.ds,
            )
        idx = reference_indices(
            nearest, float(speed), s.mpc.horizon, s.mpc.dt, s.path.ds,
            st.lookahead_max_samples, track.last_index, limit,
        )
        boost = 0.0
        boost_leader = self.graph.boost_leader.get(i)
        if boost_leader is not None:
            yaw = float(track.center_yaw[nearest])
            rel = sc.formation.relative_offset(i, boost_leader)[None, :]
            offset = path_to_global(rel, np.array([yaw]))[0]
            lag = along_track_lag(x[:2], self.measured[boost_leader, :2] + offset, yaw)
            boost = speed_boost(lag, st.boost_gain, st.boost_cap)
        ref = reference_states(track, idx, float(x[2]), boost, s.limits.v_max)
        w = s.weights
        yaw_ref = track.center_yaw[idx]
        parts = [
            tracking_terms(ref, np.asarray(w.q), np.asarray(w.qf)),
            lateral_terms(ref, yaw_ref, w.lateral),
            velocity_terms(ref[:, 3], w.velocity),
        ]
        for c in self.couplings_of(i):
            other = self.shared.predictions[c.other]
            # the pair's chord is oriented like the path midway between the two robots
            mid = (idx + np.minimum(self.shared.indices[c.other], sc.tracks[c.other].last_index)) // 2
            mid = np.minimum(mid, track.last_index)
            relaxed = relax_offset(
                sc.formation.relative_offset(i, c.other),
                track.center_curvature[mid],
                s.formation.relax_sx,
                s.formation.relax_sy,
            )
            target_xy = other[1:, :2] + path_to_global(relaxed, track.center_yaw[mid])
            theta = other[1:, 2]
            theta = theta - 2.0 * np.pi * np.round((theta[0] - x[2]) / (2.0 * np.pi))
            frame = track.center_yaw[mid] if st.formation_frame == "path" else None
            parts.append(
                formation_terms(
                    target_xy, theta, c.w_x, c.w_y, c.w_theta, frame, deadband_m=s.formation.deadband_m
                )
            )
        return StateTerms.stack(parts), ref, idx

    # -- the loop --------------------------------------------------------------------------

    def measure(self) -> np.ndarray:
        """The states the controllers see: the true states plus measurement noise, filtered if enabled."""
        noise = self.settings.noise
        n = self.state.shape[0]
        std = np.array([
            noise.measurement_position_std, noise.measurement_position_std,
            noise.measurement_heading_std, noise.measurement_speed_std,
        ])
        if not np.any(std):  # no draw at all: a noise-free run uses no random numbers
            z = self.state.copy()
        else:
            z = self.state + self.rng.normal(0.0, 1.0, (n, 4)) * std
        return z if self.estimator is None else self.estimator.correct(z)

    def braking_inputs(self) -> np.ndarray:
        """Inputs that brake every robot at up to ``a_max`` and bring its yaw rate to 0."""
        lim = self.settings.limits
        step_w = lim.domega_max * self.settings.mpc.dt
        a = np.clip(-self.state[:, 3] / self.settings.mpc.dt, -lim.a_max, lim.a_max)
        omega = np.clip(0.0, self.u_prev[:, 1] - step_w, self.u_prev[:, 1] + step_w)
        return np.column_stack([a, omega])

    def run(self) -> RunLog:
        """Simulate until every robot is at its goal, the run is aborted or time runs out."""
        sc = self.scenario
        s = self.settings
        dt = s.mpc.dt
        n = sc.formation.size
        horizon = s.mpc.horizon
        max_steps = int(np.floor(self.max_time_s / dt + 1e-9))
        states = [self.state.copy()]
        inputs, refs, preds, progress_log = [], [], [], []
        step_times, iterations, fallbacks = [], [], []
        qp_times: list[float] = []
        qp_failures = 0
        outcome, time_to_goal = "timeout", None
        wall_start = time.perf_counter()
        goals = np.array([tr.goal for tr in sc.tracks])
        faults = s.faults
        delay: list[np.ndarray] = [np.zeros((n, 2))] * s.noise.control_delay_steps
        nominal = np.array([sc.formation.nominal_distance(i, j) for i, j in sc.formation.side_pairs])
        side_i = np.array([p[0] for p in sc.formation.side_pairs])
        side_j = np.array([p[1] for p in sc.formation.side_pairs])
        braking, abort_reason = False, None
        modes: list[str] = []
        blends: list[float] = []
        sim_step_times: list[float] = []
        for k in range(max_steps):
            step_start = time.perf_counter()
            t_now = k * dt
            stopping = 0 <= faults.stop_robot and t_now >= faults.stop_time_s
            stopped_robot = faults.stop_robot if stopping else -1
            self.measured = self.measure()
            self.update_mode()
            modes.append(self.graph.name if self.hybrid is None else self.hybrid.mode)
            blends.append(float(self.graph.name == "single") if self.hybrid is None else self.hybrid.blend)
            # shift everyone's last prediction by one step: read until re-solved
            last = self.shared.predictions
            ext = step(last[:, -1], self.shared.plans[:, -1], dt)
            self.shared.predictions = np.concatenate([last[:, 1:], ext[:, None, :]], axis=1)
            u_now = np.zeros((n, 2))
            ref_now = np.zeros((n, 4))
            pred_now = np.zeros((n, horizon + 1, 4))
            times = np.zeros(n)
            its = np.zeros(n, dtype=int)
            fb = np.zeros(n, dtype=bool)
            for i in self.graph.solve_order:
                if braking:
                    break
                terms, ref, idx = self.robot_terms(i)
                result = self.controllers[i].solve(self.measured[i], self.u_prev[i], terms)
                self.shared.predictions[i] = result.prediction
                self.shared.indices[i] = idx
                self.shared.plans[i] = result.u
                u_now[i] = result.u[0]
                ref_now[i] = ref[0]
                pred_now[i] = result.prediction
                times[i] = result.step_time_s
                its[i] = result.iterations
                fb[i] = result.fallback is not None
                qp_times.extend(result.qp_times_s)
                qp_failures += result.qp_failures
            if braking:
                u_now = self.braking_inputs()
            elif delay:
                delay.append(u_now)
                u_now = delay.pop(0)
            applied = u_now.copy()
            if s.noise.actuation_std > 0 and not braking:
                applied += self.rng.normal(0.0, s.noise.actuation_std, (n, 2))
            if stopped_robot >= 0:
                applied[stopped_robot] = 0.0
                self.state[stopped_robot, 3] = 0.0
                u_now[stopped_robot] = 0.0
            self.state = step(self.state, applied, dt)
            if stopped_robot >= 0:
                self.state[stopped_robot] = states[-1][stopped_robot]
                self.state[stopped_robot, 3] = 0.0
            self.u_prev = u_now
            if self.estimator is not None:  # odometry: the inputs the robots commanded
                self.estimator.predict(u_now)
            states.append(self.state.copy())
            inputs.append(u_now)
            refs.append(ref_now)
            preds.append(pred_now)
            progress_log.append(self.nearest.copy())
            step_times.append(times)
            iterations.append(its)
            fallbacks.append(fb)
            sim_step_times.append(time.perf_counter() - step_start)
            if braking:
                if np.all(np.abs(self.state[:, 3]) < 1e-3):
                    outcome = "aborted"
                    break
                continue
            at_goal = np.hypot(*(self.state[:, :2] - goals).T) <= s.goal.tolerance
            stopped = np.abs(self.state[:, 3]) < s.goal.stop_speed
            if np.all(at_goal & stopped):
                outcome, time_to_goal = "goal", round((k + 1) * dt, 9)
                break
            if faults.break_tolerance_m > 0:
                pos = self.state[:, :2]
                dist = np.hypot(*(pos[side_i] - pos[side_j]).T)
                worst = int(np.argmax(np.abs(dist - nominal)))
                if abs(dist[worst] - nominal[worst]) > faults.break_tolerance_m:
                    i, j = sc.formation.side_pairs[worst]
                    braking = True
                    abort_reason = (
                        f"formation break: robots {i}-{j} {abs(dist[worst] - nominal[worst]):.2f} m from "
                        f"their {nominal[worst]:.2f} m at t = {(k + 1) * dt:.2f} s "
                        f"(tolerance {faults.break_tolerance_m:.2f} m); all robots braked"
                    )
        wall = time.perf_counter() - wall_start
        steps = len(inputs)
        return RunLog(
            t=np.round(np.arange(steps + 1) * dt, 9),
            states=np.array(states),
            inputs=np.array(inputs).reshape(steps, n, 2),
            references=np.array(refs).reshape(steps, n, 4),
            predictions=np.array(preds).reshape(steps, n, horizon + 1, 4),
            progress=np.array(progress_log, dtype=int).reshape(steps, n),
            step_times_s=np.array(step_times).reshape(steps, n),
            iterations=np.array(iterations, dtype=int).reshape(steps, n),
            fallbacks=np.array(fallbacks, dtype=bool).reshape(steps, n),
            qp_times_s=np.array(qp_times),
            qp_failures=qp_failures,
            outcome=outcome,
            abort_reason=abort_reason,
            modes=np.array(modes[:steps], dtype=object),
            sim_step_times_s=np.array(sim_step_times),
            blend=np.array(blends[:steps]),
            mode_switches=0 if self.hybrid is None else self.hybrid.switches,
            time_to_goal_s=time_to_goal,
            wall_time_s=wall,
        )
