"""The safety layer of a run: bodies, the filter, the team monitor and the stopped-robot fault.

The simulation loop calls, each step: :meth:`SafetyLayer.filter` on the
inputs the controllers (or the team's braking) ask for, :meth:`stop_fault` on
the inputs about to reach the plant, and the monitor. What the filter did is
kept per step for the run's metrics (:func:`filter_metrics`).
"""

from __future__ import annotations

import time

import numpy as np

from formation_mpc.core.sim_kernels import braking_inputs, hold_stopped, stop_fault_inputs
from formation_mpc.sim.estimator import SafetyEstimator
from formation_mpc.sim.monitor import TeamMonitor
from formation_mpc.sim.safety_filter import SafetyFilter
from formation_mpc.world.bodies import body_radii


def noise_allowance(settings, estimator: SafetyEstimator) -> tuple[float, float]:
    """Widening of the pair keep-out and of the rack keep-out for the estimate's uncertainty (m).

    ``safety.noise_sigmas`` standard deviations of a pair's relative position
    (``sqrt(2)`` times one robot's), where one robot's combines the position
    estimate's and the heading estimate's over the braking distance
    ``speed.cruise^2 / (2 a_max)``: ``sqrt(sp^2 + (st L)^2)``.
    """
    braking = settings.speed.cruise**2 / (2.0 * settings.limits.a_max)
    one = float(np.hypot(estimator.std[0], estimator.std[2] * braking))
    k = settings.safety.noise_sigmas
    return k * np.sqrt(2.0) * one, k * one


def make_filter(scenario, radii: np.ndarray, allowance: tuple[float, float] = (0.0, 0.0)) -> SafetyFilter:
    """The :class:`SafetyFilter` of a scenario: bodies, margin (plus ``allowance``), racks, arena, bounds."""
    s = scenario.settings
    margin = s.safety.margin_m
    world = getattr(scenario, "world", None)
    racks = np.zeros((0, 4)) if world is None else np.ascontiguousarray(world.racks, dtype=float)
    arena = np.zeros(0) if world is None or world.arena is None else np.asarray(world.arena, dtype=float)
    return SafetyFilter(
        radii=np.asarray(radii, dtype=float),
        pair_margin=margin + allowance[0],
        racks=racks,
        rack_keep=radii + margin + allowance[1],
        arena=arena,
        limits=(s.limits.v_min, s.limits.v_max, s.limits.a_max, s.limits.omega_max),
        domega_step=s.limits.domega_max * s.mpc.dt,
        dt=s.mpc.dt,
        fault_slack=margin + allowance[0],
    )


class SafetyLayer:
    """Filter, monitor and fault model of one run (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (formation, settings, optional ``world``).
    """

    def __init__(self, scenario) -> None:
        s = scenario.settings
        self.settings = s
        self.radii = body_radii(scenario.formation, s.robot.radius_m)
        self.estimator = SafetyEstimator(s.noise, s.mpc.dt, s.speed.cruise)
        self.allowance = noise_allowance(s, self.estimator)
        self.safety_filter = make_filter(scenario, self.radii, self.allowance) if s.safety.filter else None
        self.monitor = TeamMonitor(scenario.formation, self.radii, s.faults, s.mpc.dt)
        self.nominal: list[np.ndarray] = []  # the asked inputs, in blocks (k, n, 2) of consecutive steps
        self.barrier: list[float] = []
        self.infeasible: list[bool] = []
        self.times_s: list[float] = []
        self._stopped = np.zeros(scenario.formation.size, dtype=bool)
        self._commanded: np.ndarray | None = None
        self._scenario = scenario
        self._placeholder: SafetyFilter | None = None  # (screen_arguments with the filter off)

    def braking(self, state: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The team's braking inputs: each robot to rest at up to ``a_max``, yaw rate to 0 (the backup)."""
        lim = self.settings.limits
        dt = self.settings.mpc.dt
        return braking_inputs(
            np.ascontiguousarray(state, dtype=float),
            np.ascontiguousarray(u_prev, dtype=float),
            lim.a_max,
            lim.domega_max * dt,
            dt,
        )

    def filter(self, measured: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The inputs to apply: ``u_nom`` made safe for the ``measured`` states (as asked with no filter)."""
        u_nom = np.array(u_nom, dtype=float)
        self.nominal.append(u_nom[None])
        self._commanded = u_nom
        f = self.safety_filter
        if f is None:
            return u_nom
        start = time.perf_counter()
        estimator = self.estimator
        estimate = measured if estimator.exact else estimator.update(measured, u_prev)
        u, h, infeasible = f.apply(estimate, u_nom, u_prev)
        self.times_s.append(time.perf_counter() - start)
        self.barrier.append(h)
        self.infeasible.append(infeasible)
        self._commanded = u
        return u

    def filter_arguments(self) -> tuple:
        """``(on, (geo, fixed_pairs, raw), (sqp_iterations, bisections), floor, estimation)`` of the
        filter, for the compiled loop (:func:`~formation_mpc.sim.run_kernel.run_steps`); ``estimation``
        is ``(exact, estimate, held, fusion)`` of :attr:`estimator`
        (:func:`~formation_mpc.core.sim_kernels.fuse_estimate`).

        With the filter off, ``on`` is False and the rest are a filter's of
        this scenario's shapes, never read (the loop keeps one compiled form).
        """
        f = self.safety_filter
        if f is None:
            if self._placeholder is None:
                self._placeholder = make_filter(self._scenario, self.radii)
            f = self._placeholder
        on = self.safety_filter is not None
        n = self.radii.shape[0]
        estimation = (self.estimator.exact, *self.estimator.arrays(n), self.estimator.fusion)
        return on, (f.geo, f.fixed_pairs, f._raw), (f.sqp_iterations, f.bisections), f._floor, estimation

    def filtered_steps(self, nominal: np.ndarray, records: tuple, first: int, applied: np.ndarray) -> None:
        """Keep what :meth:`filter` keeps, for steps the compiled loop filtered.

        ``nominal`` (K, n, 2) the inputs asked at steps ``first`` to
        ``first + K - 1``; ``records`` the loop's ``(filter_s, margin,
        infeasible)`` per step index; ``applied`` (n, 2) the inputs of the
        last of those steps.
        """
        steps = len(nominal)
        self.nominal.append(np.array(nominal, dtype=float))
        if steps:
            self._commanded = applied.copy()
        if self.safety_filter is None:
            return
        times_s, margins, infeasible = (r[first : first + steps] for r in records)
        self.times_s.extend(times_s.tolist())
        self.barrier.extend(margins.tolist())
        self.infeasible.extend(infeasible.tolist())

    def commanded(self, taken: np.ndarray) -> np.ndarray:
        """What the robots commanded this step (the filter's output, before any fault), else ``taken``."""
        out, self._commanded = self._commanded, None
        return taken if out is None else out

    def stop_fault(self, t: float, state: np.ndarray, applied: np.ndarray, u_prev: np.ndarray) -> int:
        """Override the stopped robot's inputs in ``applied`` (in place) from ``faults.stop_time_s``.

        The robot brakes at ``faults.stop_decel`` with its yaw rate returning to
        0 (0: its speed is set to 0 at once), then stays where it came to rest.

        Returns
        -------
        int
            The stopped robot, or -1 before the fault.
        """
        fa = self.settings.faults
        r = fa.stop_robot
        if r < 0 or t < fa.stop_time_s:
            return -1
        stop_fault_inputs(r, state, applied, np.ascontiguousarray(u_prev, dtype=float), self._stopped,
                          self.stop_fault_data()[1])
        return r

    def stop_fault_data(self) -> tuple:
        """``(stopped (n,), (stop_decel, domega_step, dt))`` of
        :func:`~formation_mpc.core.sim_kernels.stop_fault_inputs`: which robots have come to rest, and
        the fault's deceleration (m/s^2), yaw-rate step (rad/s) and step (s)."""
        s = self.settings
        dt = s.mpc.dt
        return self._stopped, (float(s.faults.stop_decel), float(s.limits.domega_max * dt), float(dt))

    def annotate(self, log):
        """``log`` with what the layer kept: asked inputs, filter timings and infeasible steps, radii."""
        steps, n = log.inputs.shape[:2]
        nominal = np.concatenate(self.nominal)[:steps] if self.nominal else np.zeros((0, n, 2))
        log.nominal_inputs = nominal if nominal.shape[0] == steps else None
        log.filter_times_s = np.array(self.times_s)
        log.filter_infeasible = np.array(self.infeasible, dtype=bool)
        log.radii = self.radii
        return log

    def after_step(self, stopped_robot: int, before: np.ndarray, state: np.ndarray) -> None:
        """Keep a stopped robot at rest where it stopped (in place on ``state``)."""
        if stopped_robot < 0:
            return
        before_r = np.ascontiguousarray(before[stopped_robot], dtype=float)
        hold_stopped(stopped_robot, before_r, state, self._stopped)
