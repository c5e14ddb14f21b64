"""The hybrid strategy's switching logic and its runs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formation_mpc import simulate
from formation_mpc.control.hybrid import (
    DUAL,
    SINGLE,
    HybridState,
    blended_couplings,
    curvature_ahead,
    update,
)
from formation_mpc.settings.schema import StrategySettings
from formation_mpc.world.strategies import Coupling, LeaderGraph

SETTINGS = replace(
    StrategySettings(),
    hybrid_enter_curvature=0.6,
    hybrid_exit_curvature=0.3,
    hybrid_min_dwell_s=1.0,
    hybrid_blend_s=0.5,
)


def test_curvature_ahead_reads_the_window() -> None:
    kappa = np.zeros(100)
    kappa[50] = -0.9
    assert curvature_ahead(kappa, 30, 19) == 0.0
    assert curvature_ahead(kappa, 30, 20) == pytest.approx(0.9)
    assert curvature_ahead(kappa, 99, 20) == 0.0


def test_hysteresis_and_dwell() -> None:
    dt = 0.05
    state = HybridState()
    state = update(state, 0.7, SETTINGS, dt)
    assert state.mode == "single" and state.switches == 1
    # between the thresholds: stays single
    for _ in range(40):
        state = update(state, 0.45, SETTINGS, dt)
    assert state.mode == "single" and state.switches == 1
    # below the exit threshold but inside the dwell time after a fresh switch: no switch back
    state = update(HybridState(), 0.7, SETTINGS, dt)
    for _ in range(5):
        state = update(state, 0.1, SETTINGS, dt)
    assert state.mode == "single"
    for _ in range(20):
        state = update(state, 0.1, SETTINGS, dt)
    assert state.mode == "dual" and state.switches == 2


def test_blend_ramps_over_the_transition_time() -> None:
    dt = 0.05
    state = update(HybridState(), 1.0, SETTINGS, dt)
    assert state.blend == pytest.approx(dt / SETTINGS.hybrid_blend_s)
    for _ in range(8):
        state = update(state, 1.0, SETTINGS, dt)
    assert state.blend == pytest.approx(9 * dt / SETTINGS.hybrid_blend_s)
    state = update(state, 1.0, SETTINGS, dt)
    assert state.blend == pytest.approx(1.0)
    state = update(state, 1.0, SETTINGS, dt)
    assert state.blend == 1.0


def test_blended_couplings_scale_both_graphs() -> None:
    dual = LeaderGraph("dual", (Coupling(2, 0, 8.0, 3.0),), (0, 1, 2), {}, {})
    single = LeaderGraph("single", (Coupling(2, 0, 1.0, 3.0, 5.0),), (0, 1, 2), {}, {})
    mix = blended_couplings(dual, single, 0.25, 2)
    assert [(c.w_x, c.w_y, c.w_theta) for c in mix] == [(6.0, 2.25, 0.0), (0.25, 0.75, 1.25)]
    assert blended_couplings(dual, single, 0.0, 2) == (Coupling(2, 0, 8.0, 3.0),)


def test_hybrid_switches_on_the_turn_and_logs_its_modes() -> None:
    r = simulate(strategy="hybrid", path="turn")
    modes = r.log.modes
    assert set(modes) == {"dual", "single"}
    assert r.metrics["mode_switches"] >= 2
    dt = r.scenario.settings.mpc.dt
    assert r.metrics["time_in_single_s"] == pytest.approx(np.sum(modes == "single") * dt, abs=1e-9)
    assert r.metrics["time_in_dual_s"] == pytest.approx(np.sum(modes == "dual") * dt, abs=1e-9)
    # single-leader through the turn only: some of the run, not all of it
    assert 0.5 <= r.metrics["time_in_single_s"] <= r.metrics["sim_time_s"] - 5.0
    # blend moves by at most dt / blend time per step: the controls see no jump in weights
    assert np.max(np.abs(np.diff(r.log.blend))) <= 0.05 / 0.5 + 1e-12


def test_hybrid_stays_dual_on_the_gentle_curves() -> None:
    r = simulate(strategy="hybrid", path="curved")
    d = simulate(strategy="dual", path="curved")
    assert r.metrics["mode_switches"] == 0
    np.testing.assert_array_equal(r.log.states, d.log.states)


# ----------------------------------------------------------------- switching rules at their edges

EXACT = replace(SETTINGS, hybrid_min_dwell_s=1.0, hybrid_blend_s=0.5)


def test_thresholds_are_strict_and_a_switch_waits_exactly_the_dwell() -> None:
    """Enter above 0.6 (not at it), leave below 0.3 (not at it); dt 0.25 s makes 1 s exact."""
    dt = 0.25
    assert update(HybridState(), 0.6, EXACT, dt).mode == "dual"
    state = update(HybridState(), 0.61, EXACT, dt)
    assert (state.mode, state.switches, state.since_switch_s) == ("single", 1, 0.0)
    for k in range(1, 4):
        state = update(state, 0.0, EXACT, dt)  # 0.25, 0.5, 0.75 s: within the dwell
        assert state.mode == "single" and state.since_switch_s == 0.25 * k
    state = update(state, 0.29, EXACT, dt)  # 1.0 s: the dwell is over exactly now
    assert (state.mode, state.switches, state.since_switch_s) == ("dual", 2, 0.0)
    # 0.3 is not below the exit threshold 0.3
    assert update(HybridState("single", 1.0, 5.0, 1), 0.3, EXACT, dt).mode == "single"
    # the dwell restarts after the switch back: a sharp turn right after waits for it
    state = update(state, 0.9, EXACT, dt)
    assert state.mode == "dual" and state.switches == 2


def test_a_sharp_turn_in_single_mode_is_not_a_new_switch() -> None:
    state = HybridState(mode="single", blend=1.0, since_switch_s=5.0, switches=1)
    state = update(state, 0.9, EXACT, 0.05)
    assert (state.mode, state.switches, state.blend) == ("single", 1, 1.0)


def test_blend_ramps_back_down_after_leaving_single_mode() -> None:
    dt = 0.05
    state = HybridState(mode="single", blend=1.0, since_switch_s=5.0, switches=1)
    state = update(state, 0.0, EXACT, dt)
    assert state.mode == "dual" and state.blend == pytest.approx(0.9)
    for k in range(2, 11):
        state = update(state, 0.0, EXACT, dt)
        assert state.blend == pytest.approx(max(1.0 - 0.1 * k, 0.0), abs=1e-12)
    # ten steps of 0.1 leave a round-off residue (1e-16); the next step lands on 0 exactly
    state = update(state, 0.0, EXACT, dt)
    assert state.blend == 0.0


def test_zero_blend_time_switches_the_weights_at_once() -> None:
    state = update(HybridState(), 0.9, replace(EXACT, hybrid_blend_s=0.0), 0.05)
    assert state.blend == 1.0


def test_curvature_ahead_at_the_end_of_the_path_is_zero() -> None:
    kappa = np.full(100, 0.5)
    assert curvature_ahead(kappa, 100, 20) == 0.0
    assert curvature_ahead(kappa, 99, 0) == 0.5


def test_blended_couplings_at_the_ends_hold_one_graph_only() -> None:
    dual = LeaderGraph("dual", (Coupling(2, 0, 8.0, 3.0),), (0, 1, 2), {}, {})
    single = LeaderGraph("single", (Coupling(2, 0, 1.0, 3.0, 5.0),), (0, 1, 2), {}, {})
    assert blended_couplings(dual, single, 1.0, 2) == (Coupling(2, 0, 1.0, 3.0, 5.0),)
    assert blended_couplings(dual, single, 0.0, 2) == (Coupling(2, 0, 8.0, 3.0),)
    assert blended_couplings(dual, single, 0.5, 1) == ()


def _readable_update(state: HybridState, kappa_ahead: float, settings: StrategySettings,
                     dt: float) -> HybridState:
    """The switching rule as it reads (the oracle of the compiled step_mode that update calls)."""
    mode = state.mode
    since = state.since_switch_s + dt
    switches = state.switches
    if since >= settings.hybrid_min_dwell_s:
        if mode == DUAL and kappa_ahead > settings.hybrid_enter_curvature:
            mode, since, switches = SINGLE, 0.0, switches + 1
        elif mode == SINGLE and kappa_ahead < settings.hybrid_exit_curvature:
            mode, since, switches = DUAL, 0.0, switches + 1
    target = 1.0 if mode == SINGLE else 0.0
    rate = dt / settings.hybrid_blend_s if settings.hybrid_blend_s > 0 else 1.0
    blend = float(np.clip(state.blend + np.clip(target - state.blend, -rate, rate), 0.0, 1.0))
    return HybridState(mode=mode, blend=blend, since_switch_s=since, switches=switches)


@pytest.mark.parametrize("blend_s", [0.0, 0.35, 2.0])
def test_update_equals_the_rule_as_it_reads_bit_for_bit(blend_s: float) -> None:
    rng = np.random.default_rng(int(blend_s * 100))
    settings = replace(SETTINGS, hybrid_blend_s=blend_s)
    a = b = HybridState()
    steps = np.arange(2000)
    kappa = np.abs(0.45 + 0.4 * np.sin(steps / 40.0) + rng.normal(0.0, 0.05, steps.size))  # across both
    for value in kappa:
        a, b = update(a, value, settings, 0.05), _readable_update(b, value, settings, 0.05)
        assert a == b
    assert a.switches > 4


def test_curvature_ahead_equals_the_window_maximum() -> None:
    rng = np.random.default_rng(5)
    kappa = rng.normal(0.0, 0.5, 300)
    for index, ahead in [(0, 0), (0, 10), (17, 40), (290, 40), (299, 0), (300, 5), (400, 5)]:
        stop = min(kappa.size, index + ahead + 1)
        want = float(np.max(np.abs(kappa[index:stop]))) if stop > index else 0.0
        assert curvature_ahead(kappa, index, ahead) == want
