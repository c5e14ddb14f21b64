"""The cost rows of eq. 8 and eqs. 16-18 (control/costs.py), evaluated on hand-picked states.

Each group of :class:`StateTerms` is turned into its cost
``sum w * excess(M x - t)**2`` and compared with the paper's formula written
out by hand: tracking with ``Q`` on stages ``1 .. T-1`` and ``Qf`` on the last
stage only; the lateral (cross-track) error along the path *normal*; the
velocity error; the formation terms in the global and the path frame.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.costs import formation_terms, lateral_terms, tracking_terms, velocity_terms
from formation_mpc.qp.problem import StateTerms


def cost(terms: StateTerms, states: np.ndarray) -> float:
    """State cost of ``terms`` at states x_1 .. x_T (T, 4)."""
    residual = np.einsum("kmj,kj->km", terms.rows, states) - terms.targets
    return float(np.sum(terms.weights * terms.excess(residual) ** 2))


def per_stage(terms: StateTerms, states: np.ndarray) -> np.ndarray:
    residual = np.einsum("kmj,kj->km", terms.rows, states) - terms.targets
    return np.sum(terms.weights * terms.excess(residual) ** 2, axis=1)


RNG = np.random.default_rng(7)
REF = np.column_stack([np.linspace(0, 1, 5), np.linspace(2, 3, 5), np.linspace(0.1, 0.5, 5), np.full(5, 2.0)])


def test_tracking_uses_q_on_every_stage_but_the_last_and_qf_on_the_last_eq8() -> None:
    """Eq. 8: sum_{k<T} ||x_k - x_ref||_Q^2 + ||x_T - x_ref||_Qf^2, with Q != Qf."""
    q = np.array([500.0, 400.0, 20.0, 1.0])
    qf = np.array([7.0, 9.0, 3.0, 11.0])
    terms = tracking_terms(REF, q, qf)
    delta = np.array([[0.1, -0.2, 0.05, 0.3]] * 5)
    stages = per_stage(terms, REF + delta)
    by_hand_q = 500 * 0.01 + 400 * 0.04 + 20 * 0.0025 + 1 * 0.09  # 21.14
    by_hand_qf = 7 * 0.01 + 9 * 0.04 + 3 * 0.0025 + 11 * 0.09  # 1.4275
    np.testing.assert_allclose(stages, [by_hand_q] * 4 + [by_hand_qf], rtol=1e-12)
    # each state component is tracked separately: a unit error in theta alone costs its weight
    one = np.zeros((5, 4))
    one[:, 2] = 1.0
    np.testing.assert_allclose(per_stage(terms, REF + one), [20, 20, 20, 20, 3], rtol=1e-12)
    assert cost(terms, REF) == 0.0


def test_tracking_terminal_weight_with_a_horizon_of_one_is_qf() -> None:
    terms = tracking_terms(REF[:1], np.ones(4), np.full(4, 3.0))
    assert cost(terms, REF[:1] + 1.0) == pytest.approx(12.0)


@pytest.mark.parametrize("psi", [0.0, 0.4, np.pi / 2, 2.5, -1.2])
def test_lateral_error_is_the_distance_along_the_path_normal_eq8(psi: float) -> None:
    """The extra lateral penalty weighs the cross-track error: a step along the normal costs
    w d^2, a step along the tangent costs nothing; the row's value is the signed error (left > 0)."""
    yaw = np.full(5, psi)
    terms = lateral_terms(REF, yaw, 300.0)
    tangent = np.array([np.cos(psi), np.sin(psi), 0.0, 0.0])
    normal = np.array([-np.sin(psi), np.cos(psi), 0.0, 0.0])
    assert cost(terms, REF + 0.2 * normal) == pytest.approx(5 * 300.0 * 0.04)
    assert cost(terms, REF + 0.7 * tangent) == pytest.approx(0.0, abs=1e-9)
    # heading and speed errors are not lateral errors
    assert cost(terms, REF + np.array([0.0, 0.0, 1.0, 1.0])) == pytest.approx(0.0, abs=1e-12)
    residual = np.einsum("kmj,kj->km", terms.rows, REF + 0.2 * normal) - terms.targets
    np.testing.assert_allclose(residual, 0.2, rtol=1e-12)


def test_velocity_term_weighs_the_speed_error_only() -> None:
    terms = velocity_terms(np.array([1.0, 2.0, 3.0]), 5.0)
    states = np.zeros((3, 4))
    states[:, :3] = RNG.normal(size=(3, 3))  # positions and heading do not count
    states[:, 3] = [1.5, 2.0, 2.0]
    assert cost(terms, states) == pytest.approx(5.0 * (0.25 + 0.0 + 1.0))


def test_formation_cost_global_frame_eqs16_18() -> None:
    """w_x (x - x_t)^2 + w_y (y - y_t)^2 + w_theta (theta - theta_t)^2, per stage."""
    target = np.array([[1.0, 2.0], [1.5, 2.5]])
    theta = np.array([0.2, 0.3])
    terms = formation_terms(target, theta, 1000.0, 3000.0, 500.0)
    states = np.array([[1.1, 1.8, 0.25, 9.0], [1.5, 2.6, 0.0, -4.0]])
    by_hand = [1000 * 0.01 + 3000 * 0.04 + 500 * 0.0025, 0 + 3000 * 0.01 + 500 * 0.09]
    np.testing.assert_allclose(per_stage(terms, states), by_hand, rtol=1e-12)


def test_formation_cost_eq18_paper_mode_weighs_y_only() -> None:
    """Eq. 18 as written: w_y (y_0 - y_1 - dy01)^2; an x deviation is free (w_x = 0, w_theta = 0)."""
    terms = formation_terms(np.array([[0.0, 0.5]]), np.array([0.0]), 0.0, 3000.0, 0.0)
    assert cost(terms, np.array([[4.0, 0.5, 1.0, 0.0]])) == 0.0
    assert cost(terms, np.array([[0.0, 0.6, 0.0, 0.0]])) == pytest.approx(3000 * 0.01)


@pytest.mark.parametrize("psi", [0.0, np.pi / 2, 0.9, -2.0])
def test_formation_cost_path_frame_weighs_along_and_cross_track(psi: float) -> None:
    target = np.array([[2.0, -0.5]])
    terms = formation_terms(target, np.array([0.0]), 1000.0, 3000.0, 0.0, frame_yaw=np.array([psi]))
    tangent = np.array([np.cos(psi), np.sin(psi)])
    normal = np.array([-np.sin(psi), np.cos(psi)])
    position = target[0] + 0.1 * tangent - 0.2 * normal
    states = np.array([[*position, 0.0, 0.0]])
    assert cost(terms, states) == pytest.approx(1000 * 0.01 + 3000 * 0.04)
    # at psi = pi/2 the along-track direction is global y: the weights swap relative to the global frame
    if psi == np.pi / 2:
        states = np.array([[2.1, -0.5, 0.0, 0.0]])  # 0.1 m in global x = 0.1 m to the right
        assert cost(terms, states) == pytest.approx(3000 * 0.01)


def test_formation_deadband_costs_only_the_excess() -> None:
    terms = formation_terms(np.array([[0.0, 0.0]]), np.array([0.0]), 100.0, 200.0, 50.0, deadband_m=0.05)
    # x 0.03 inside the window; y 0.08 is 0.03 beyond it; heading 0.1 has no window
    states = np.array([[0.03, -0.08, 0.1, 0.0]])
    assert cost(terms, states) == pytest.approx(200 * 0.03**2 + 50 * 0.01)
    with pytest.raises(ValueError, match="deadband_m"):
        formation_terms(np.zeros((1, 2)), np.zeros(1), 1.0, 1.0, 1.0, deadband_m=-0.1)


def test_no_deadband_array_without_a_window() -> None:
    """A zero window leaves ``deadband`` None: the plain least-squares rows (and the fast path)."""
    assert formation_terms(np.zeros((2, 2)), np.zeros(2), 1.0, 1.0, 1.0, deadband_m=0.0).deadband is None
    windowed = formation_terms(np.zeros((2, 2)), np.zeros(2), 1.0, 1.0, 1.0, deadband_m=0.1).deadband
    np.testing.assert_array_equal(windowed, [[0.1, 0.1, 0.0]] * 2)
