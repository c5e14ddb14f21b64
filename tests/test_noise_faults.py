"""Noise is reproducible from its seed; faults end a run aborted, braked and without collision."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc import simulate
from formation_mpc.errors import InputError

NOISE = [
    "noise.initial_position_std=0.02",
    "noise.initial_heading_std=0.02",
    "noise.measurement_position_std=0.01",
    "noise.measurement_heading_std=0.01",
    "noise.measurement_speed_std=0.02",
    "noise.actuation_std=0.05",
]


def test_same_seed_same_run_other_seed_other_run() -> None:
    a = simulate(strategy="dual", path="curved", overrides=NOISE, seed=3, duration_s=3.0)
    b = simulate(strategy="dual", path="curved", overrides=NOISE, seed=3, duration_s=3.0)
    c = simulate(strategy="dual", path="curved", overrides=NOISE, seed=4, duration_s=3.0)
    np.testing.assert_array_equal(a.log.states, b.log.states)
    common = min(a.log.states.shape[0], c.log.states.shape[0])  # a noisy run may end early, braked
    assert np.max(np.abs(a.log.states[:common] - c.log.states[:common])) > 1e-3


def test_initial_placement_noise_has_the_asked_spread() -> None:
    starts = np.array(
        [
            simulate(
                strategy="single",
                path="straight",
                overrides=["noise.initial_position_std=0.05"],
                seed=s,
                duration_s=0.05,
            ).log.states[0, :, :2]
            for s in range(40)
        ]
    )
    nominal = simulate(strategy="single", path="straight", duration_s=0.05).log.states[0, :, :2]
    spread = np.std((starts - nominal).ravel())
    # 320 draws of N(0, 0.05): the sample std is within 15% of 0.05 with overwhelming probability
    assert spread == pytest.approx(0.05, rel=0.15)


def test_control_delay_shifts_the_applied_inputs() -> None:
    delayed = simulate(
        strategy="single", path="straight", overrides=["noise.control_delay_steps=3"], duration_s=1.0
    )
    # the first three steps apply the zero inputs queued before the run
    assert np.all(delayed.log.inputs[:3] == 0.0)
    assert np.any(delayed.log.inputs[3] != 0.0)
    np.testing.assert_array_equal(delayed.log.states[3], delayed.log.states[0])


def test_stopped_robot_aborts_the_run_braked_and_without_collision() -> None:
    r = simulate(strategy="dual", path="turn", overrides=["faults.stop_robot=3", "faults.stop_time_s=4.0"])
    m = r.metrics
    assert m["outcome"] == "aborted"
    assert m["reached_goal"] is False
    # seen from the gap between what robot 3 predicted and what it did, within a few steps
    assert m["abort_reason"].startswith("fault: robot 3")
    assert float(m["abort_reason"].split("at t = ")[1].split(" s")[0]) <= 4.3
    final = r.log.states[-1]
    assert np.all(np.abs(final[:, 3]) < 1e-3)
    assert m["contact_steps"] == 0 and m["min_clearance_m"] >= 0.0
    # robot 3 brakes at faults.stop_decel (5 m/s^2) from t = 4 s, then stays where it came to rest
    k = int(round(4.0 / 0.05))
    v = r.log.states[k:, 3, 3]
    assert np.all(np.diff(v) >= -5.0 * 0.05 - 1e-9)
    rest = k + int(np.argmax(v < 1e-12))
    after = r.log.states[rest:, 3, :2]
    np.testing.assert_allclose(after, np.broadcast_to(r.log.states[rest, 3, :2], after.shape))
    # braking respects the acceleration limit
    assert np.max(np.abs(r.log.inputs[:, :, 0])) <= 5.0 + 1e-9


def test_slow_robot_respects_its_own_speed_limit() -> None:
    r = simulate(
        strategy="single", path="straight", overrides=["faults.slow_robot=2", "faults.slow_v_max=1.5"]
    )
    assert np.max(r.log.states[:, 2, 3]) <= 1.5 + 1e-6
    assert np.max(r.log.states[:, 0, 3]) > 2.0


def test_fault_robot_must_exist() -> None:
    with pytest.raises(InputError, match="faults.stop_robot"):
        simulate(strategy="dual", path="turn", overrides=["faults.stop_robot=4"])


def test_no_abort_in_the_paper_scenarios() -> None:
    for strategy in ("single", "dual"):
        assert simulate(strategy=strategy, path="turn").metrics["outcome"] == "goal"
