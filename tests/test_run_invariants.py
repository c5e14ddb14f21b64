"""Invariants over the logs of real runs, checked at every step through the public API.

Runs: two paper scenarios, the composite warehouse route (hybrid), a 3x2 grid
team through the turn in the path frame, and a noisy run. Each is simulated once per module;
the checks read only :func:`formation_mpc.api.simulate` and ``RunResult.log``:

* every plan (recovered from the logged prediction, which is the rollout of
  the plan from the measured state) starts with the controller's input (the
  applied one before the safety filter, ``log.nominal_inputs``), and keeps
  the input bounds, the yaw-rate change bound and the speed bounds (eqs. 10-13);
* the reference sample is never behind the robot's progress, at most the
  look-ahead clamp ahead of it and at most the goal;
* the reference speed is the profile's, lifted by at most the boost cap and
  never above the braking cap or ``v_max``; a robot without a boost leader gets
  no boost at all;
* a rear robot's reference is never past its leader's unlock limit (IV-F);
* progress never goes back and moves at most the search window per step;
* the reference heading is within pi of the robot's measured heading.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.api import RunResult, simulate
from formation_mpc.control.reference import unlock_limits
from formation_mpc.world.model import step

RUNS = {
    "single/turn": dict(strategy="single", path="turn"),
    "dual/curved": dict(strategy="dual", path="curved"),
    "hybrid/composite": dict(strategy="hybrid", path="composite"),
    # a 3x2 grid aborts on the composite route (a formation break near t = 12 s) and on the turn
    # in the global frame; it reaches the goal of the turn in the path frame
    "dual-grid/turn": dict(
        strategy="dual", path="turn",
        overrides=['formation.shape="grid:3x2:0.5"', 'strategy.formation_frame="path"'],
    ),
    "single/curved-noisy": dict(
        strategy="single", path="curved", seed=11,
        overrides=["noise.measurement_position_std=0.01", "noise.measurement_heading_std=0.01",
                   "noise.measurement_speed_std=0.02", "noise.actuation_std=0.05"],
    ),
}
NOISE_FREE = [k for k in RUNS if "noisy" not in k]


@pytest.fixture(scope="module")
def runs() -> dict[str, RunResult]:
    return {key: simulate(**kwargs) for key, kwargs in RUNS.items()}


def controller_inputs(log) -> np.ndarray:  # noqa: ANN001 - a RunLog
    """The controllers' inputs (S, n, 2) before the safety filter (the applied ones with no filter)."""
    nominal = getattr(log, "nominal_inputs", None)
    return log.inputs if nominal is None else nominal


def reference_samples(result: RunResult) -> np.ndarray:
    """Sample index (S, n) of each logged first reference on the robot's own path (an exact match)."""
    log = result.log
    out = np.zeros(log.progress.shape, dtype=int)
    for i, track in enumerate(result.scenario.tracks):
        ref = log.references[:, i, :2]
        d = np.hypot(track.path.x[None, :] - ref[:, :1], track.path.y[None, :] - ref[:, 1:2])
        out[:, i] = np.argmin(d, axis=1)
        assert np.all(d[np.arange(d.shape[0]), out[:, i]] == 0.0), "the reference is a path sample"
    return out


@pytest.mark.parametrize("key", list(RUNS))
def test_the_runs_finish(runs: dict[str, RunResult], key: str) -> None:
    r = runs[key]
    assert r.log.outcome == "goal", key
    assert r.metrics["solver_failures"] == 0
    assert r.log.steps == round(r.log.time_to_goal_s / r.scenario.settings.mpc.dt)


@pytest.mark.parametrize("key", list(RUNS))
def test_every_applied_input_is_the_first_of_a_plan_within_bounds(runs: dict, key: str) -> None:
    r = runs[key]
    log, s = r.log, r.scenario.settings
    dt, lim = s.mpc.dt, s.limits
    pred = log.predictions
    # the plan is the rollout's input sequence: a = dv / dt, omega = dtheta / dt (eqs. 6-7)
    a = np.diff(pred[..., 3], axis=2) / dt
    omega = np.diff(pred[..., 2], axis=2) / dt
    nominal = controller_inputs(log)
    np.testing.assert_allclose(a[:, :, 0], nominal[..., 0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(omega[:, :, 0], nominal[..., 1], rtol=0, atol=1e-8)
    # the prediction is the model's rollout of that plan from the measured state (eqs. 4-7)
    for k in (0, log.steps // 2, log.steps - 1):
        for i in range(pred.shape[1]):
            for j in range(pred.shape[2] - 1):
                np.testing.assert_allclose(
                    pred[k, i, j + 1], step(pred[k, i, j], np.array([a[k, i, j], omega[k, i, j]]), dt),
                    rtol=0, atol=1e-9,
                )
    tol = 1e-6
    assert np.all(np.abs(a) <= lim.a_max + tol)
    assert np.all(np.abs(omega) <= lim.omega_max + tol)
    previous = np.concatenate([np.zeros((1, log.inputs.shape[1])), log.inputs[:-1, :, 1]])  # as applied
    rate = np.diff(np.concatenate([previous[:, :, None], omega], axis=2), axis=2)
    assert np.all(np.abs(rate) <= lim.domega_max * dt + tol)
    v = pred[:, :, 1:, 3]
    assert np.all(v >= lim.v_min - tol) and np.all(v <= lim.v_max + tol)


@pytest.mark.parametrize("key", NOISE_FREE)
def test_noise_free_the_prediction_starts_at_the_true_state(runs: dict[str, RunResult], key: str) -> None:
    """Where the safety filter left the controller's input alone the next true state is the
    prediction's; where it changed it, the model's step of the applied input."""
    r = runs[key]
    log, dt = r.log, r.scenario.settings.mpc.dt
    np.testing.assert_array_equal(log.predictions[:, :, 0], log.states[:-1])
    kept = np.all(log.inputs == controller_inputs(log), axis=2)
    assert kept.mean() > 0.5, "the filter leaves most inputs alone on these runs"
    np.testing.assert_allclose(log.predictions[:, :, 1][kept], log.states[1:][kept], rtol=0, atol=1e-12)
    for k, i in zip(*np.nonzero(~kept), strict=True):
        np.testing.assert_allclose(log.states[k + 1, i], step(log.states[k, i], log.inputs[k, i], dt),
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("key", list(RUNS))
def test_reference_sample_lookahead_and_progress(runs: dict[str, RunResult], key: str) -> None:
    r = runs[key]
    s = r.scenario.settings
    idx = reference_samples(r)
    progress = r.log.progress
    last = np.array([tr.last_index for tr in r.scenario.tracks])
    unlocked = np.zeros_like(idx, dtype=bool)
    for robot in r.scenario.strategy.unlock_leader:
        unlocked[:, robot] = True
    free = ~unlocked
    assert np.all(idx[free] >= progress[free])
    assert np.all(idx - progress <= s.strategy.lookahead_max_samples)
    assert np.all(idx <= last)
    step_ = np.diff(progress, axis=0)
    assert np.all(step_ >= 0) and np.all(step_ <= s.path.search_window)
    # the first reference is one step ahead: (k + 1) dt with k = 0, at the profile speed
    if s.strategy.lookahead_speed == "reference" and not unlocked.any():
        for i, track in enumerate(r.scenario.tracks):
            ahead = np.rint(track.speed[progress[:, i]] * s.mpc.dt / s.path.ds).astype(int)
            ahead = np.minimum(ahead, s.strategy.lookahead_max_samples)
            expected = np.minimum(progress[:, i] + ahead, last[i])
            np.testing.assert_array_equal(idx[:, i], expected)


@pytest.mark.parametrize("key", list(RUNS))
def test_reference_speed_within_profile_boost_and_caps(runs: dict[str, RunResult], key: str) -> None:
    r = runs[key]
    s = r.scenario.settings
    idx = reference_samples(r)
    v_ref = r.log.references[..., 3]
    boosted = set(r.scenario.strategy.boost_leader)
    if s.strategy.name == "hybrid":
        boosted |= {i for i in range(r.scenario.formation.size) if i != 0}
    for i, track in enumerate(r.scenario.tracks):
        base = np.minimum(track.speed[idx[:, i]], s.limits.v_max)
        cap = track.speed_cap[idx[:, i]]
        assert np.all(v_ref[:, i] >= base - 1e-12), i
        assert np.all(v_ref[:, i] <= s.limits.v_max + 1e-12)
        if i not in boosted:
            np.testing.assert_array_equal(v_ref[:, i], base)
            continue
        lifted = v_ref[:, i] > base
        assert np.all(v_ref[lifted, i] <= cap[lifted] + 1e-12), "a boost never lifts above the speed cap"
        assert np.all(v_ref[:, i] - base <= s.strategy.boost_cap + 1e-12)
    assert np.any(v_ref[:, sorted(boosted)] > np.minimum(
        np.stack([tr.speed[idx[:, i]] for i, tr in enumerate(r.scenario.tracks)], axis=1),
        s.limits.v_max,
    )[:, sorted(boosted)] + 1e-9), "some robot was boosted in this run"


@pytest.mark.parametrize("key", [k for k in RUNS if not k.startswith("hybrid")])
def test_rear_reference_never_past_the_leaders_unlock_limit(runs: dict[str, RunResult], key: str) -> None:
    """IV-F, from the logged references: this step's leader sample minus the gap, curvature-shifted."""
    r = runs[key]
    s = r.scenario.settings
    idx = reference_samples(r)
    along = r.scenario.formation.offsets[:, 0]
    spacing = r.scenario.formation.row_spacing
    bound = 0
    for robot, leader in r.scenario.strategy.unlock_leader.items():
        lead = r.scenario.tracks[leader]
        gap = s.strategy.unlock_gap_m + float(along[leader] - along[robot]) - spacing
        limit = unlock_limits(idx[:, leader], lead.center_curvature[idx[:, leader]], gap,
                              s.strategy.unlock_curvature_gain, s.path.ds)
        assert np.all(idx[:, robot] <= np.maximum(limit, 0)), (robot, leader)
        # the leader's own reference is strictly ahead whenever the gap is positive
        assert np.all(idx[:, robot] <= idx[:, leader])
        bound += int(np.sum(idx[:, robot] == np.maximum(limit, 0)))
    assert bound > 0, "the unlock limit was reached at some step"


@pytest.mark.parametrize("key", list(RUNS))
def test_reference_heading_within_pi_of_the_measured_heading(runs: dict[str, RunResult], key: str) -> None:
    log = runs[key].log
    measured_heading = log.predictions[:, :, 0, 2]
    assert np.all(np.abs(log.references[..., 2] - measured_heading) <= np.pi)
