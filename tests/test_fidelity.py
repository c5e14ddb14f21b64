"""The authors' scripts' mechanisms: each setting does what its doc says, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_mpc.control.controller import scripts_linearize
from formation_mpc.control.costs import heading_terms, speed_matching_terms
from formation_mpc.control.fidelity_terms import uses_fidelity_terms
from formation_mpc.control.input_costs import adjust_condensed, adjusted_cost, jerk_matrix
from formation_mpc.control.reference import (
    adjusted_reference_speed,
    reference_yaw_curvature,
    scripts_unlock_limit,
)
from formation_mpc.experiments.fidelity import MECHANISMS, differing_fields, with_fields
from formation_mpc.qp.condense import condense
from formation_mpc.qp.problem import Bounds, MpcProblem, StateTerms
from formation_mpc.settings.presets import preset_settings
from formation_mpc.settings.schema import SpeedSettings, apply_overrides, paper_config
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.formation import square_formation
from formation_mpc.world.path import spline_path
from formation_mpc.world.scenarios import build_scenario, rigid_offset_path
from formation_mpc.world.speed import scripts_speed_profile
from formation_mpc.world.strategies import dual_leader, single_leader


def test_scripts_linearize_zeroes_the_speed_after_the_first_step_and_the_affine_term() -> None:
    x_bar = np.array([[0.0, 0.0, 0.3, 2.0], [0.1, 0.0, 0.4, 2.1]])
    A, B, C = scripts_linearize(x_bar, np.zeros((2, 2)), 0.05)
    assert A[0, 0, 2] == pytest.approx(-2.0 * math.sin(0.3) * 0.05)  # the measured speed at step 0
    assert A[0, 1, 2] == pytest.approx(2.0 * math.cos(0.3) * 0.05)
    assert A[1, 0, 2] == 0.0 and A[1, 1, 2] == 0.0  # speed 0 from step 1 on
    assert A[1, 0, 3] == pytest.approx(math.cos(0.4) * 0.05)
    assert np.all(C == 0.0)
    assert B[0, 3, 0] == 0.05 and B[0, 2, 1] == 0.05


def test_scripts_speed_profile_shares_the_offset_curvature_and_reverses_the_taper() -> None:
    sp = SpeedSettings(taper_samples=10)
    kappa = np.concatenate([np.zeros(5), np.full(20, 0.5)])
    v = scripts_speed_profile(kappa, 0.354, sp)
    assert v[0] == 3.0  # straight: cruise
    ck = 0.5 / (1.0 - 0.5 * 0.354)
    assert v[5] == pytest.approx(0.5 / (ck + 1e-4))
    assert v[-10] == pytest.approx(0.0, abs=1e-15)  # factor 0.5 (1 + cos(pi)) ten samples before the end
    assert v[-1] == pytest.approx(0.5 / (ck + 1e-4) * 0.5 * (1 + math.cos(math.pi / 10)))


def test_rigid_offset_path_moves_rear_paths_back_along_the_path() -> None:
    line = spline_path(np.array([[0.0, 0.0], [10.0, 0.0]]), 0.1)
    rear_left = rigid_offset_path(line, -0.25, 0.25)
    assert rear_left.x[0] == pytest.approx(-0.25) and rear_left.y[0] == pytest.approx(0.25)
    assert rear_left.x[-1] == pytest.approx(9.75)
    assert np.allclose(rear_left.yaw, line.yaw)


def test_lateral_full_paths_run_every_robot_to_the_centerline_end() -> None:
    base = paper_config("single")
    full = apply_overrides(base, {"formation": {"offset_paths": "lateral-full"}})
    short, long = build_scenario(base, "straight"), build_scenario(full, "straight")
    assert short.tracks[2].goal[0] == pytest.approx(19.5) and long.tracks[2].goal[0] == pytest.approx(20.0)
    assert np.allclose(long.tracks[2].path.y, 0.25) and long.tracks[2].last_index == long.tracks[0].last_index


def test_parameter_sampling_spaces_samples_wider_in_the_turn_and_drops_the_end() -> None:
    turn = np.array([[0, 0], [5, 0], [10, 0], [15, 0], [15, 2], [15, 5]], dtype=float)
    arc = spline_path(turn, 0.1)
    param = spline_path(turn, 0.1, sampling="parameter")
    assert len(param) == len(np.arange(0.0, 20.0, 0.1)) == 200  # chord length 20 m, end excluded
    steps = np.hypot(np.diff(param.x), np.diff(param.y))
    assert 0.12 < steps.max() < 0.13 and np.allclose(np.diff(arc.s)[:-1], 0.1, atol=1e-6)
    assert np.allclose(np.diff(param.s), steps, rtol=1e-3)


def test_scripts_unlock_limit_is_the_leader_index_minus_four_with_a_signed_shift() -> None:
    assert scripts_unlock_limit(100, 1.0, 0.354, 4, 4.0, behind=True, last_index=200) == 97  # + round(1.416)
    assert scripts_unlock_limit(100, -1.0, 0.354, 4, 4.0, behind=True, last_index=200) == 95
    assert scripts_unlock_limit(100, 1.0, 0.354, 4, 4.0, behind=False, last_index=200) == 96
    assert scripts_unlock_limit(2, 0.0, 0.354, 4, 4.0, behind=True, last_index=200) == 0


def test_adjusted_reference_speed_floors_and_zero_end() -> None:
    v = np.array([0.5, 3.0, 3.0])
    idx = np.array([190, 195, 196])  # a 201-sample path: the last 5 samples are 196..200
    assert np.allclose(adjusted_reference_speed(v, idx, 201, 0.0, 5, 0.0), [0.5, 3.0, 0.0])
    assert np.allclose(adjusted_reference_speed(v, idx, 201, 1.0, 5, 0.0), [1.0, 3.0, 0.0])
    assert np.allclose(adjusted_reference_speed(v, idx, 201, 1.0, 5, 2.5), [2.5, 3.0, 2.5])
    assert adjusted_reference_speed(v, idx, 201, 0.0, 0, 0.0) is v or np.array_equal(
        adjusted_reference_speed(v, idx, 201, 0.0, 0, 0.0), v
    )


def test_reference_yaw_curvature_divides_by_reference_travel() -> None:
    kappa = reference_yaw_curvature(np.array([0.0, 0.1, 0.3]), np.array([1.0, 2.0, 2.0]), 0.05)
    assert np.allclose(kappa, [0.1 / 0.051, 0.2 / 0.101, 0.0])


def test_speed_matching_row_is_the_scripts_target_speed() -> None:
    # robot 3 follows robot 1 from 0.5 m behind: d = (-0.5, 0), unrotated
    d = np.array([-0.5, 0.0])
    terms = speed_matching_terms(np.array([[1.0, 0.0]]), d, np.array([3.0]), 1.5, 0.5, 10.0)
    x = np.array([0.4, 0.0, 0.0, 2.0])
    # Single-Leader.py: target = v_ref + 1.5 * (-(p - p_leader) . d) + 0.5 |d| = 3 - 0.45 + 0.25
    v_error = 2.0 - (3.0 + 1.5 * (-((0.4 - 1.0) * -0.5)) + 0.25)
    assert terms.rows[0, 0] @ x - terms.targets[0, 0] == pytest.approx(v_error) == pytest.approx(-0.8)
    assert terms.weights[0, 0] == 10.0


def test_heading_terms_weigh_the_reference_yaw() -> None:
    terms = heading_terms(np.array([0.2, 0.3]), 1000.0)
    assert terms.rows[1, 0] @ np.array([0.0, 0.0, 0.5, 1.0]) - terms.targets[1, 0] == pytest.approx(0.2)
    assert np.all(terms.weights == 1000.0)


def test_scripts_single_graph_has_robot_3_follow_robot_1() -> None:
    settings = apply_overrides(paper_config("single"), {"strategy": {"single_graph": "scripts"}})
    graph = single_leader(settings, square_formation())
    assert [(c.robot, c.other) for c in graph.couplings] == [(1, 0), (2, 0), (3, 1)]
    assert graph.unlock_leader == {1: 0, 2: 0, 3: 0}
    assert graph.boost_leader == {1: 0, 2: 0, 3: 1}


def test_scripts_peer_coupling_weighs_both_components_and_heading() -> None:
    settings = apply_overrides(paper_config("dual"), {"strategy": {"peer_coupling": "scripts"}})
    graph = dual_leader(settings, square_formation())
    assert {(c.robot, c.other, c.w_x, c.w_y, c.w_theta) for c in graph.couplings} == {
        (0, 1, 8000.0, 3000.0, 1000.0), (1, 0, 8000.0, 3000.0, 1000.0),
        (2, 0, 8000.0, 3000.0, 1000.0), (3, 1, 8000.0, 3000.0, 1000.0),
    }


def _problem(horizon: int = 5) -> MpcProblem:
    rng = np.random.default_rng(3)
    A = np.broadcast_to(np.eye(4), (horizon, 4, 4)).copy()
    A[:, 0, 3] = 0.05
    B = np.zeros((horizon, 4, 2))
    B[:, 3, 0] = B[:, 2, 1] = 0.05
    terms = StateTerms(
        rows=rng.normal(size=(horizon, 2, 4)), targets=rng.normal(size=(horizon, 2)),
        weights=np.ones((horizon, 2)),
    )
    return MpcProblem(
        x0=rng.normal(size=4), A=A, B=B, C=np.zeros((horizon, 4)), state_terms=terms,
        r=np.array([0.1, 0.1]), rd=np.array([0.5, 1.0]), u_prev=np.array([0.7, -0.2]),
        bounds=Bounds(5.0, 2.0, -5.0, 5.0, 0.25),
    )


def test_jerk_matrix_is_the_second_difference_of_a() -> None:
    u = np.array([[1.0, 9.0], [3.0, 9.0], [7.0, 9.0], [8.0, 9.0]])
    assert np.allclose(jerk_matrix(4) @ u.ravel(), [7 - 6 + 1, 8 - 14 + 3])


def test_adjusted_condensed_qp_equals_the_term_by_term_cost() -> None:
    problem = _problem()
    u = np.random.default_rng(4).normal(size=(5, 2))
    for jerk, from_applied in ((500.0, False), (0.0, False), (100.0, True)):
        qp = adjust_condensed(condense(problem), problem, jerk, from_applied)
        flat = u.ravel()
        value = 0.5 * flat @ qp.H @ flat + qp.f @ flat + qp.constant
        assert value == pytest.approx(adjusted_cost(problem, u, jerk, from_applied), rel=1e-9)
        first_omega_free = qp.upper_g[problem.horizon] > 1e6
        assert first_omega_free == (not from_applied)


def test_default_settings_use_none_of_the_scripts_mechanisms() -> None:
    assert not uses_fidelity_terms(paper_config("single"))
    assert not uses_fidelity_terms(paper_config("dual"))
    assert uses_fidelity_terms(preset_settings("paper-scripts", "single"))


def test_peer_prediction_previous_reads_last_steps_unshifted_prediction() -> None:
    settings = preset_settings("paper-scripts", "dual")
    sim = Simulation(build_scenario(settings, "straight")).team
    sim.previous_predictions = sim.shared.predictions + 1.0
    from formation_mpc.control.fidelity_terms import _prediction_of

    assert np.array_equal(_prediction_of(sim, 0, 1), sim.previous_predictions[1])  # 1 not solved yet
    assert np.array_equal(_prediction_of(sim, 1, 0), sim.shared.predictions[0])  # 0 solved before 1
    assert np.array_equal(_prediction_of(sim, 2, 0), sim.shared.predictions[0])


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_mechanisms_cover_every_difference_between_preset_and_default(strategy: str) -> None:
    scripts, default = preset_settings("paper-scripts", strategy), paper_config(strategy)
    fields = [f for m in MECHANISMS for f in m.fields]
    assert len(fields) == len(set(fields))
    assert set(differing_fields(scripts, default)) <= set(fields)
    values = {f: getattr(getattr(default, f.split(".")[0]), f.split(".")[1]) for f in fields}
    back = with_fields(scripts, values)
    assert back == default


def test_every_mechanism_differs_for_some_strategy() -> None:
    diffs = set()
    for strategy in ("single", "dual"):
        diffs |= set(differing_fields(preset_settings("paper-scripts", strategy), paper_config(strategy)))
    assert [m.key for m in MECHANISMS if not diffs & set(m.fields)] == []


def test_linearization_at_zero_speed_needs_no_affine_term() -> None:
    from formation_mpc.world.model import linearize

    _, _, C = linearize(np.array([[1.0, 2.0, 0.7, 0.0]]), np.array([[0.3, 0.1]]), 0.05)
    assert np.all(C == 0.0)


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_paper_scripts_straight_deviation_is_along_the_path(strategy: str) -> None:
    from formation_mpc import simulate

    result = simulate(settings=preset_settings("paper-scripts", strategy), path="straight")
    states = result.log.states
    assert np.max(np.abs(states[:, :, 1] - states[0, :, 1])) < 1e-12
    assert np.max(np.abs(states[:, :, 2])) < 1e-12
    assert result.metrics["formation_deviation_mean_m"] > 0.02
