"""simulate() in two parts, and the bench's figure of the fixed cost of a run."""

from __future__ import annotations

from formation_mpc.api import prepare_simulation, run_result, simulate
from formation_mpc.experiments.targets import fixed_cost, format_targets

TIMING = ("wall_time_s", "realtime_factor", "solve_time_median_us", "robot_step_time_median_us",
          "filter_time_median_us")


def untimed(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING}


def test_the_two_parts_around_the_run_are_simulate() -> None:
    for strategy, path in (("dual", "curved"), ("dual-full", "turn")):
        whole = simulate(strategy=strategy, path=path, seed=4, duration_s=2.0)
        sim = prepare_simulation(strategy=strategy, path=path, seed=4, duration_s=2.0)
        parts = run_result(sim, sim.run(), strategy)
        assert untimed(parts.metrics) == untimed(whole.metrics)
        assert parts.metrics["strategy"] == ("dual-full" if strategy == "dual-full" else "dual")
        assert (parts.log.states == whole.log.states).all()


def test_the_fixed_cost_is_measured_on_each_paper_scenario_and_reported() -> None:
    fixed = fixed_cost(1)
    paper = [f"{s} {p}" for s in ("single", "dual") for p in ("straight", "turn", "curved")]
    assert sorted(fixed) == sorted(paper)
    assert all(0 < v < 1000 for v in fixed.values())
    data = {
        "targets": [],
        "dual_curved": {k: {"rtf_cpu": 1, "rtf_wall": 1} for k in ("simulate", "simulation_run")},
        "horizons": {}, "robots": {},
        "qp": {"qp_us": 1, "daqp_c_floor_us": 1, "qps_per_robot_step": 1, "distance_to_floor": 1},
        "fixed_cost_ms": fixed,
    }
    assert "fixed cost of simulate()" in format_targets(data)


def test_prepare_simulation_takes_its_parameters_by_name_or_position_as_simulate_does() -> None:
    import inspect

    import pytest

    parameters = inspect.signature(prepare_simulation).parameters.values()
    assert inspect.Parameter.empty not in [p.default for p in parameters]
    by_name = prepare_simulation(strategy="dual", path="turn", seed=2, duration_s=1.0)
    by_position = prepare_simulation("dual", "turn", seed=2, duration_s=1.0)
    assert by_name.scenario.settings == by_position.scenario.settings
    assert by_name.run().states.tobytes() == by_position.run().states.tobytes()
    with pytest.raises(TypeError):
        prepare_simulation(strategy="dual", progress=None)
    with pytest.raises(TypeError):
        prepare_simulation("dual", strategy="dual")


def test_the_horizon_ceiling_counts_every_qp_of_the_run_and_is_reported() -> None:
    import numpy as np

    from formation_mpc.experiments.targets import horizon_ceiling
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.simulation import Simulation
    from formation_mpc.world.scenarios import build_scenario

    ceiling = horizon_ceiling(3, reps=1)
    log = Simulation(build_scenario(resolve_settings("dual", None, ["mpc.horizon=3"]), "curved")).run()
    assert ceiling["qps_per_robot_step"] == np.mean(log.iterations)  # the same QPs as the core's run
    sim_s = log.steps * float(log.t[1] - log.t[0])
    per_step_s = ceiling["daqp_c_us_per_step"] * 1e-6
    assert abs(ceiling["ceiling_rtf"] * per_step_s * log.steps - sim_s) < 1e-9 * sim_s
    data = {
        "targets": [],
        "dual_curved": {k: {"rtf_cpu": 1, "rtf_wall": 1} for k in ("simulate", "simulation_run")},
        "horizons": {}, "horizon_ceilings": {"3": ceiling}, "robots": {},
        "qp": {"qp_us": 1, "daqp_c_floor_us": 1, "qps_per_robot_step": 1, "distance_to_floor": 1},
    }
    assert f"T=3: {ceiling['ceiling_rtf']:.0f}x" in format_targets(data)
