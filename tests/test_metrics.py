"""Run metrics on hand-made trajectories whose answers are known in closed form."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formation_mpc.settings.schema import paper_config
from formation_mpc.sim.metrics import (
    formation_deviation,
    min_pair_distance,
    run_metrics,
    summarize,
    tracking_error,
)
from formation_mpc.sim.simulation import RunLog
from formation_mpc.world.formation import square_formation
from formation_mpc.world.path import spline_path
from formation_mpc.world.scenarios import build_scenario

SQUARE = square_formation(0.5)
# robots 0 front-left, 1 front-right, 2 rear-left, 3 rear-right, heading +x, centred at the origin
NOMINAL = np.array([[0.25, 0.25], [0.25, -0.25], [-0.25, 0.25], [-0.25, -0.25]])


def rotated(points: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return points @ np.array([[c, s], [-s, c]])


def test_perfect_square_has_zero_deviation_anywhere() -> None:
    positions = np.stack([NOMINAL, NOMINAL + [3.0, -1.0], rotated(NOMINAL, 0.7) + [5.0, 2.0]])
    dev = formation_deviation(positions, SQUARE)
    assert dev.shape == (3, 4)
    np.testing.assert_allclose(dev, 0.0, atol=1e-15)


def test_stretched_side_gives_known_mean_and_max() -> None:
    # the right side moves 0.1 m further right: front and rear sides become 0.6 m long
    stretched = NOMINAL.copy()
    stretched[[1, 3], 1] -= 0.1
    dev = formation_deviation(stretched[None], SQUARE)[0]
    pairs = SQUARE.side_pairs
    expected = {(0, 1): 0.1, (2, 3): 0.1, (0, 2): 0.0, (1, 3): 0.0}
    np.testing.assert_allclose(dev, [expected[p] for p in pairs], atol=1e-15)
    # one robot moved 0.1 m outward: (0, 1) grows to 0.6, (1, 3) to hypot(0.5, 0.1)
    single = NOMINAL.copy()
    single[1, 1] -= 0.1
    centerline = spline_path(np.array([[-5.0, 0.0], [5.0, 0.0]]))
    start = NOMINAL[None]
    out = summarize(np.concatenate([start, stretched[None], single[None]]), SQUARE, centerline)
    side = np.hypot(0.5, 0.1) - 0.5
    assert out["formation_deviation_mean_m"] == pytest.approx((0.2 + 0.1 + side) / 8, abs=1e-15)
    assert out["formation_deviation_max_m"] == pytest.approx(0.1, abs=1e-15)


def test_summary_skips_the_start_row() -> None:
    centerline = spline_path(np.array([[-5.0, 0.0], [5.0, 0.0]]))
    broken = NOMINAL * 3.0  # a 1.5 m square at the start only
    out = summarize(np.stack([broken, NOMINAL, NOMINAL]), SQUARE, centerline)
    assert out["formation_deviation_max_m"] == pytest.approx(0.0, abs=1e-15)
    # the minimum pair distance does look at every recorded time, the start included
    assert out["min_pair_distance_m"] == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize("shift", [0.0, 0.3, -0.45])
def test_tracking_error_of_a_displaced_centroid(shift: float) -> None:
    centerline = spline_path(np.array([[0.0, 0.0], [10.0, 0.0]]))
    along = np.linspace(1.0, 9.0, 5)
    positions = np.stack([NOMINAL + [x, shift] for x in along])
    np.testing.assert_allclose(tracking_error(positions, centerline), abs(shift), atol=1e-12)


def test_tracking_error_on_a_rotated_centerline() -> None:
    heading = np.pi / 3
    direction = np.array([np.cos(heading), np.sin(heading)])
    normal = np.array([-np.sin(heading), np.cos(heading)])
    centerline = spline_path(np.array([[0.0, 0.0], 8.0 * direction]))
    positions = np.stack([rotated(NOMINAL, heading) + d * direction + 0.2 * normal for d in (2.0, 4.0)])
    np.testing.assert_allclose(tracking_error(positions, centerline), 0.2, atol=1e-9)


def test_min_pair_distance() -> None:
    positions = np.stack([NOMINAL, NOMINAL, NOMINAL])
    positions[1, 2] = [0.2, 0.25]  # robot 2 drifts to 0.05 m from robot 0 at the middle time
    assert min_pair_distance(positions) == pytest.approx(0.05, abs=1e-15)
    positions[2, 3] = [0.25, -0.22]  # robot 3 comes to 0.03 m from robot 1 at the last time
    assert min_pair_distance(positions) == pytest.approx(0.03, abs=1e-15)


def hand_built_log(states: np.ndarray, outcome: str, time_to_goal: float | None) -> RunLog:
    """A RunLog of ``S = len(states) - 1`` steps with hand-picked timing and fallbacks."""
    steps, n = states.shape[0] - 1, states.shape[1]
    fallbacks = np.zeros((steps, n), dtype=bool)
    fallbacks[0, 1] = True
    fallbacks[-1, 3] = True
    return RunLog(
        t=np.arange(steps + 1) * 0.05,
        states=states,
        inputs=np.zeros((steps, n, 2)),
        references=np.zeros((steps, n, 4)),
        predictions=np.zeros((steps, n, 6, 4)),
        progress=np.zeros((steps, n), dtype=int),
        step_times_s=np.full((steps, n), 1e-3),
        iterations=np.full((steps, n), 2),
        fallbacks=fallbacks,
        qp_times_s=np.array([1e-4, 3e-4, 2e-4, 5e-4, 4e-4]),
        qp_failures=3,
        outcome=outcome,
        abort_reason=None,
        time_to_goal_s=time_to_goal,
        wall_time_s=0.015,
    )


@pytest.fixture(scope="module")
def straight_scenario():
    return build_scenario(paper_config("single"), "straight")


def test_run_metrics_of_a_hand_built_goal_run(straight_scenario) -> None:
    start = straight_scenario.initial_states
    states = np.stack([start + [0.1 * k, 0.0, 0.0, 0.0] for k in range(4)])  # 3 steps, rigid square
    metrics = run_metrics(hand_built_log(states, "goal", 0.15), straight_scenario, "dense")
    assert metrics["strategy"] == "single"
    assert metrics["path"] == "straight"
    assert metrics["backend"] == "dense"
    assert metrics["outcome"] == "goal"
    assert metrics["reached_goal"] is True
    assert metrics["abort_reason"] is None
    assert metrics["time_to_goal_s"] == 0.15
    assert metrics["steps"] == 3
    assert metrics["sim_time_s"] == pytest.approx(0.15)
    assert metrics["solver_failures"] == 2
    assert metrics["qp_failures"] == 3
    assert metrics["qp_solves"] == 5
    assert metrics["solve_time_median_us"] == pytest.approx(300.0)
    assert metrics["iterations_mean"] == pytest.approx(2.0)
    assert metrics["wall_time_s"] == pytest.approx(0.015)
    assert metrics["realtime_factor"] == pytest.approx(10.0)
    assert metrics["formation_deviation_mean_m"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["tracking_error_max_m"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["min_pair_distance_m"] == pytest.approx(0.5, abs=1e-12)


def test_run_metrics_of_a_hand_built_timeout(straight_scenario) -> None:
    start = straight_scenario.initial_states
    states = np.stack([start, start + [0.0, 0.2, 0.0, 0.0]])
    metrics = run_metrics(hand_built_log(states, "timeout", None), straight_scenario, "cvxpy")
    assert metrics["outcome"] == "timeout"
    assert metrics["reached_goal"] is False
    assert metrics["time_to_goal_s"] is None
    assert metrics["steps"] == 1
    assert metrics["backend"] == "cvxpy"
    assert metrics["tracking_error_mean_m"] == pytest.approx(0.2, abs=1e-12)


# ----------------------------------------------------------------- every key, the edges

RUN_KEYS = {
    "strategy", "path", "backend", "robots", "outcome", "abort_reason", "reached_goal", "time_to_goal_s",
    "sim_time_s", "steps", "formation_deviation_mean_m", "formation_deviation_max_m", "shape_error_mean_m",
    "shape_error_max_m", "payload_tolerance_m", "payload_margin_m", "tracking_error_mean_m",
    "tracking_error_max_m", "min_pair_distance_m", "control_effort", "solver_failures", "qp_failures",
    "qp_solves", "solve_time_median_us", "robot_step_time_median_us", "iterations_mean", "time_in_single_s",
    "time_in_dual_s", "mode_switches", "wall_time_s", "realtime_factor",
    # the bodies, the safety filter and the validity checks
    "min_clearance_m", "contact_steps", "first_contact", "goal_reached_s", "solver_fallbacks", "valid",
    "acceleration_violations", "speed_violations", "yaw_rate_violations", "yaw_rate_change_violations",
    "filter_interventions", "filter_intervention_steps", "filter_infeasible_steps", "filter_share",
    "filter_da_max_mps2", "filter_da_mean_mps2", "filter_domega_max_radps", "filter_domega_mean_radps",
    "filter_time_median_us",
}


def test_run_metrics_keys_and_the_values_a_hand_built_run_gives() -> None:
    from dataclasses import replace

    settings = paper_config("single")
    settings = replace(settings, formation=replace(settings.formation, payload_tolerance_m=0.3))
    scenario = build_scenario(settings, "straight")
    start = scenario.initial_states
    states = np.stack([start + [0.1 * k, 0.0, 0.0, 0.0] for k in range(4)])
    states[2, 1, 1] += 0.05  # robot 1 off by 5 cm at one step: side 0-1 is 0.55 m there
    log = hand_built_log(states, "goal", 0.15)
    log.inputs[1, 0] = (1.0, -0.5)
    log.modes = np.array(["single", "dual", "single"], dtype=object)
    log.mode_switches = 2
    m = run_metrics(log, scenario, "dense")
    assert set(m) == RUN_KEYS
    assert m["robots"] == 4
    assert m["control_effort"] == pytest.approx(3.0)  # up 1.5 then back down 1.5
    assert m["time_in_single_s"] == pytest.approx(0.1, abs=1e-12)
    assert m["time_in_dual_s"] == pytest.approx(0.05, abs=1e-12)
    assert m["mode_switches"] == 2
    assert m["payload_tolerance_m"] == 0.3
    assert m["payload_margin_m"] == pytest.approx(0.3 - m["shape_error_max_m"], abs=1e-12)
    assert m["formation_deviation_max_m"] == pytest.approx(0.05, abs=1e-9)
    assert m["shape_error_mean_m"] > 0
    assert m["solve_time_median_us"] == pytest.approx(300.0, rel=1e-12)
    assert m["robot_step_time_median_us"] == pytest.approx(1000.0, rel=1e-12)
    # bodies of radius r: clearance is the closest centres' distance less 2 r, and none touch
    two_radii = 2 * settings.robot.radius_m
    assert m["min_clearance_m"] == pytest.approx(m["min_pair_distance_m"] - two_radii, abs=1e-12)
    assert m["contact_steps"] == 0 and m["first_contact"] is None
    # no filter in this log: the inputs are the controllers' own
    assert m["filter_interventions"] == 0 and m["filter_share"] == 0.0 and m["filter_da_max_mps2"] == 0.0


def test_run_metrics_of_an_empty_run_and_zero_wall_time(straight_scenario) -> None:
    from dataclasses import replace

    start = straight_scenario.initial_states
    log = hand_built_log(np.stack([start, start]), "timeout", None)
    log = replace(
        log, states=start[None], inputs=log.inputs[:0], references=log.references[:0],
        predictions=log.predictions[:0], progress=log.progress[:0], step_times_s=log.step_times_s[:0],
        iterations=log.iterations[:0], fallbacks=log.fallbacks[:0], qp_times_s=np.zeros(0), wall_time_s=0.0,
    )
    m = run_metrics(log, straight_scenario, "dense")
    assert m["steps"] == 0 and m["iterations_mean"] == 0.0
    assert m["solve_time_median_us"] is None and m["robot_step_time_median_us"] is None
    assert m["realtime_factor"] is None
    assert m["time_in_single_s"] == 0.0 and m["time_in_dual_s"] == 0.0
    assert m["control_effort"] == 0.0
    assert np.isfinite(m["formation_deviation_mean_m"])  # the start row alone is measured


def test_control_effort_hand_computed() -> None:
    from formation_mpc.sim.metrics import control_effort

    inputs = np.zeros((4, 2, 2))
    inputs[1, 0] = (1.0, -0.5)
    inputs[2, 0] = (1.0, 0.5)
    inputs[3, 1] = (0.0, 2.0)
    assert control_effort(inputs) == 1.5 + 1.0 + 1.5 + 2.0
    assert control_effort(inputs[:2]) == 1.5  # two steps: one change
    assert control_effort(inputs[:1]) == 0.0
    one_robot = np.array([[[0.0, 0.0]], [[0.5, 0.25]]])
    assert control_effort(one_robot) == 0.75


def test_summarize_default_payload_tolerance_and_a_single_row() -> None:
    f = square_formation(0.5)
    positions = (f.offsets + [1.0, 0.0])[None]
    center = spline_path(np.array([[0.0, 0.0], [5.0, 0.0]]), 0.1)
    out = summarize(positions, f, center)
    assert out["payload_tolerance_m"] == 0.1
    assert out["payload_margin_m"] == pytest.approx(0.1, abs=1e-12)
    assert out["formation_deviation_max_m"] == pytest.approx(0.0, abs=1e-12)


def test_a_squeezed_side_deviates_as_much_as_a_stretched_one() -> None:
    """| d_ij - nominal |: the right side 0.1 m closer gives front and rear sides of 0.4 m, 0.1 m off."""
    from formation_mpc.sim.metrics import shape_error

    squeezed = NOMINAL.copy()
    squeezed[[1, 3], 1] += 0.1
    dev = formation_deviation(squeezed[None], SQUARE)[0]
    expected = {(0, 1): 0.1, (2, 3): 0.1, (0, 2): 0.0, (1, 3): 0.0}
    np.testing.assert_allclose(dev, [expected[p] for p in SQUARE.side_pairs], atol=1e-15)
    shape = shape_error(squeezed[None], SQUARE)[0]
    diagonal = np.sqrt(0.5) - np.hypot(0.5, 0.4)  # the diagonals shrink too: still a positive error
    assert np.all(shape >= 0) and np.max(shape) == pytest.approx(max(0.1, diagonal), abs=1e-12)


def test_summarize_takes_from_one_distance_table_the_numbers_the_separate_metrics_give() -> None:
    from formation_mpc.sim.metrics import formation_deviation, min_pair_distance, shape_error_stats, summarize
    from formation_mpc.world.formation import make_formation
    from formation_mpc.world.path import spline_path
    from formation_mpc.world.scenarios import builtin_waypoints

    rng = np.random.default_rng(11)
    centerline = spline_path(builtin_waypoints("curved"), 0.1)
    square = make_formation("square")
    flipped = dataclasses.replace(square, side_pairs=tuple((j, i) for i, j in square.side_pairs))
    for formation in (square, flipped, make_formation("grid:3x2:0.5"), make_formation("grid:4x4:0.6")):
        for steps in (1, 2, 57, 400):
            positions = formation.offsets[None] + rng.normal(0.0, 0.05, (steps, formation.size, 2))
            positions[:, :, 0] += np.linspace(0, 20, steps)[:, None]
            got = summarize(positions, formation, centerline)
            moving = positions[1:] if steps > 1 else positions
            dev = formation_deviation(moving, formation)
            shape_mean, shape_max = shape_error_stats(moving, formation, budget_bytes=4096)
            assert got["formation_deviation_mean_m"] == float(np.mean(dev))
            assert got["formation_deviation_max_m"] == float(np.max(dev))
            assert (got["shape_error_mean_m"], got["shape_error_max_m"]) == (shape_mean, shape_max)
            assert got["min_pair_distance_m"] == min_pair_distance(positions, budget_bytes=4096)
