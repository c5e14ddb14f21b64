"""The estimator's consistency for docs/robustness.md: `python docs/estimator_consistency.py`.

1. Open loop, on the plant: 2000 seeded robots run one manoeuvre with input and
   measurement noise as the filter assumes (formation_mpc.experiments.estimator_check).
2. Closed loop: the rigid dual leader with a 10-step horizon on the composite path,
   10 seeded runs under 2 cm / 0.02 rad measurement and 0.04 actuation noise; every
   robot's estimate against its true state at every step.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from formation_mpc.experiments.estimator_check import check_consistency, turning_inputs
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.ekf import NoiseModel, nees
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.model import wrap_angle
from formation_mpc.world.scenarios import build_scenario

CLOSED_LOOP = [
    "noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04",
    "estimator.enabled=true", "mpc.horizon=10", "strategy.peer_coupling=full",
    "strategy.formation_frame=path", "formation.relax_sx=0", "formation.relax_sy=0",
]


class RecordingSimulation(Simulation):
    """A run that keeps every estimation error and covariance."""

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        super().__init__(*args, **kwargs)
        self.errors: list[np.ndarray] = []
        self.covariances: list[np.ndarray] = []

    def measure(self) -> np.ndarray:
        estimate = super().measure()
        error = estimate - self.state
        error[:, 2] = wrap_angle(error[:, 2])
        self.errors.append(error)
        self.covariances.append(self.estimator.P.copy())
        return estimate


def main() -> None:
    model = NoiseModel(0.02, 0.02, 0.02, 0.04, 0.04)
    c = check_consistency(model, model, turning_inputs(200), np.array([0.0, 0.0, 0.3, 0.5]), 0.05, 2000, 7)
    print(
        f"open loop: {c.runs} robots x {len(c.nees_mean)} steps; mean NEES {np.mean(c.nees_mean):.3f} "
        f"(consistent: 4); steps within the 99% bounds [{c.nees_bounds[0]:.3f}, {c.nees_bounds[1]:.3f}]: "
        f"{c.nees_inside:.3f}; error variance / P (x, y, theta, v): "
        f"{', '.join(f'{r:.3f}' for r in np.mean(c.variance_ratio, axis=0))}; position RMSE "
        f"{1000 * c.position_rmse_filtered_m:.1f} mm filtered, "
        f"{1000 * c.position_rmse_measured_m:.1f} mm measured"
    )
    low, high = stats.chi2.ppf([0.025, 0.975], 4)
    for speed_std in (0.0, 0.02):
        settings = resolve_settings("dual", None, [*CLOSED_LOOP, f"noise.measurement_speed_std={speed_std}"])
        scenario = build_scenario(settings, "composite")
        errors, covs = [], []
        for seed in range(10):
            sim = RecordingSimulation(scenario, seed=seed)
            sim.run()
            errors += sim.errors[1:]  # the first is the start: the filter takes the measurement as it is
            covs += sim.covariances[1:]
        e, P = np.concatenate(errors), np.concatenate(covs)
        q = nees(e, P)
        inside = np.mean((q > low) & (q < high))
        rmse = 1000 * np.sqrt(np.mean(e**2, axis=0))
        print(
            f"closed loop, speed measurement noise {speed_std} m/s: {q.size} robot steps; mean NEES "
            f"{q.mean():.2f}; within chi2(4)'s 95% range [{low:.3f}, {high:.2f}]: {inside:.3f}; "
            f"RMSE position {np.sqrt(np.mean(rmse[:2] ** 2)):.1f} mm, heading {rmse[2]:.1f} mrad, "
            f"speed {rmse[3]:.1f} mm/s"
        )


if __name__ == "__main__":
    main()
