"""The safety fields of ``metrics.json``: clearance, contacts, run validity, filter interventions.

* ``min_clearance_m``: smallest surface-to-surface distance over all pairs
  and every recorded state, the final one included (m);
* ``contact_steps``: recorded states in which any two bodies overlap;
* validity (:mod:`formation_mpc.sim.validity`): ``valid``, the limit
  violations checked from the log, ``solver_fallbacks``;
* filter: ``filter_interventions`` (robot-steps whose applied input differs
  from the asked one), ``filter_intervention_steps`` (steps with any),
  ``filter_share`` (interventions over robot-steps),
  ``filter_da_mean_mps2`` / ``filter_da_max_mps2`` and
  ``filter_domega_mean_radps`` / ``filter_domega_max_radps`` (size of the
  change of acceleration and yaw rate over the intervening robot-steps),
  ``filter_infeasible_steps`` (steps where no input kept the barrier), and
  ``filter_time_median_us`` (one filter call for the whole team, us).
"""

from __future__ import annotations

import numpy as np

from formation_mpc.sim.contacts import contact_summary
from formation_mpc.sim.validity import limit_violations, validity_summary
from formation_mpc.world.bodies import body_radii


def filter_metrics(inputs: np.ndarray, nominal: np.ndarray | None, infeasible, times_s) -> dict[str, object]:
    """The ``filter_*`` fields from applied and asked inputs (S, n, 2) (see the module docstring)."""
    if nominal is None or nominal.shape != inputs.shape:
        nominal = inputs
    change = np.abs(inputs - nominal)
    moved = np.any(change > 1e-12, axis=2)
    count = int(np.sum(moved))
    da, dw = change[:, :, 0][moved], change[:, :, 1][moved]
    times = np.asarray(times_s if times_s is not None else [], dtype=float)
    return {
        "filter_interventions": count,
        "filter_intervention_steps": int(np.sum(np.any(moved, axis=1))),
        "filter_share": float(count / moved.size) if moved.size else 0.0,
        "filter_da_mean_mps2": float(np.mean(da)) if count else 0.0,
        "filter_da_max_mps2": float(np.max(da)) if count else 0.0,
        "filter_domega_mean_radps": float(np.mean(dw)) if count else 0.0,
        "filter_domega_max_radps": float(np.max(dw)) if count else 0.0,
        "filter_infeasible_steps": int(np.sum(infeasible)) if infeasible is not None else 0,
        "filter_time_median_us": float(np.median(times) * 1e6) if times.size else None,
    }


def safety_metrics(log, scenario) -> dict[str, object]:
    """Clearance, contacts, validity and filter fields of a run's ``metrics.json``."""
    s = scenario.settings
    radii = (
        log.radii
        if getattr(log, "radii", None) is not None
        else body_radii(scenario.formation, s.robot.radius_m)
    )
    contacts = contact_summary(log.states, radii, log.t)
    v_max = np.full(scenario.formation.size, s.limits.v_max)
    if s.faults.slow_robot >= 0:
        v_max[s.faults.slow_robot] = s.faults.slow_v_max
    violations = limit_violations(log.states, log.inputs, s.limits, s.mpc.dt, v_max)
    out: dict[str, object] = {
        "min_clearance_m": contacts["min_clearance_m"],
        "contact_steps": contacts["contact_steps"],
        "first_contact": contacts["first_contact"],
        **validity_summary(contacts["contact_steps"], violations, int(np.sum(log.fallbacks))),
        **filter_metrics(
            log.inputs,
            getattr(log, "nominal_inputs", None),
            getattr(log, "filter_infeasible", None),
            getattr(log, "filter_times_s", None),
        ),
    }
    return out
