"""The per-robot reference (control/reference.py) against hand-computed values.

Section IV-D..F of the paper and DESIGN.md section 2: the look-ahead of step
``k = 1 .. T`` is ``nearest + round(v k dt / ds)``, clamped; path unlocking
holds a rear robot ``gap - min(gain |kappa|, gap)`` metres behind its leader's
reference; the speed boost is ``clip(gain * lag, 0, cap)``, never lifting a
target above the braking cap. Every expected value below is worked out by hand
in the comment beside it, not read back from the code.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.control.reference import (
    along_track_lag,
    progress_index,
    reference_indices,
    reference_states,
    speed_boost,
    unlock_limits,
)
from formation_mpc.world.path import Path
from formation_mpc.world.track import RobotTrack


def straight_track(n: int = 30, speed: np.ndarray | None = None, cap: np.ndarray | None = None,
                   yaw: np.ndarray | None = None) -> RobotTrack:
    """Samples 0.1 m apart along x; speed, cap and yaw as given (defaults: 1 m/s, 5 m/s, 0 rad)."""
    x = 0.1 * np.arange(n)
    path = Path(x=x, y=np.full(n, 2.0), yaw=np.zeros(n) if yaw is None else yaw,
                curvature=np.zeros(n), s=x.copy())
    return RobotTrack(
        path=path,
        speed=np.ones(n) if speed is None else speed,
        center_yaw=np.zeros(n),
        center_curvature=np.zeros(n),
        speed_cap=np.full(n, 5.0) if cap is None else cap,
    )


# ----------------------------------------------------------------- look-ahead (IV-D, (k + 1) dt)


def test_lookahead_of_step_k_is_v_times_k_plus_one_dt() -> None:
    """Horizon step k = 0 .. T-1 looks (k + 1) dt ahead: v = 1.2 m/s, dt 0.05 s, ds 0.1 m.

    ahead = round(1.2 * (k + 1) * 0.05 / 0.1) = round(0.6, 1.2, 1.8, 2.4, 3.0) = 1, 1, 2, 2, 3.
    """
    idx = reference_indices(10, 1.2, 5, 0.05, 0.1, max_samples=10, last_index=100)
    np.testing.assert_array_equal(idx, [11, 11, 12, 12, 13])
    # v = 2 m/s: one sample per step, the first step already one sample ahead
    np.testing.assert_array_equal(reference_indices(10, 2.0, 5, 0.05, 0.1, 10, 100), [11, 12, 13, 14, 15])


def test_lookahead_is_clamped_to_max_samples_and_the_goal() -> None:
    # v = 4 m/s: 2, 4, 6, 8, 10 samples ahead, clamped to 3
    np.testing.assert_array_equal(reference_indices(10, 4.0, 5, 0.05, 0.1, 3, 100), [12, 13, 13, 13, 13])
    # the goal sample 100 bounds every step
    np.testing.assert_array_equal(reference_indices(98, 2.0, 5, 0.05, 0.1, 10, 100), [99, 100, 100, 100, 100])
    # a negative look-ahead speed counts as 0: every step at the nearest sample
    np.testing.assert_array_equal(reference_indices(7, -3.0, 4, 0.05, 0.1, 10, 100), [7, 7, 7, 7])


def test_lookahead_respects_the_unlock_limit_never_below_zero() -> None:
    limit = np.array([12, 11, 10, -3, 20])
    idx = reference_indices(10, 2.0, 5, 0.05, 0.1, 10, 100, unlock_limit=limit)
    # min([11, 12, 13, 14, 15], max(limit, 0))
    np.testing.assert_array_equal(idx, [11, 11, 10, 0, 15])


# ----------------------------------------------------------------- path unlocking (IV-F)


def test_unlock_limit_is_the_leader_index_minus_the_gap_shifted_forward_in_curves() -> None:
    """IV-F: gap 0.4 m, gain 0.2 m per 1/m, ds 0.1 m.

    |kappa| = 0, 0.5, 1.0 (either sign) -> shift 0, 0.1, 0.2 m -> gap left 4, 3, 2 samples.
    """
    leader = np.array([50, 51, 52, 53])
    kappa = np.array([0.0, 0.5, -1.0, 1.0])
    np.testing.assert_array_equal(unlock_limits(leader, kappa, 0.4, 0.2, 0.1), [46, 48, 50, 51])


def test_unlock_shift_never_exceeds_the_gap() -> None:
    # gain * |kappa| = 1.0 m > gap 0.4 m: the shift is the whole gap, the limit is the leader's index
    np.testing.assert_array_equal(unlock_limits(np.array([30, 31]), np.array([5.0, -5.0]), 0.4, 0.2, 0.1),
                                  [30, 31])
    # no curvature gain: the full 4-sample gap everywhere
    np.testing.assert_array_equal(unlock_limits(np.array([30, 31]), np.array([5.0, -5.0]), 0.4, 0.0, 0.1),
                                  [26, 27])


# ----------------------------------------------------------------- speed boost (IV-E)


def test_along_track_lag_is_the_tangent_component() -> None:
    own, target = np.array([1.0, 1.0]), np.array([4.0, 5.0])
    assert along_track_lag(own, target, 0.0) == pytest.approx(3.0)
    assert along_track_lag(own, target, np.pi / 2) == pytest.approx(4.0)
    assert along_track_lag(own, target, np.pi) == pytest.approx(-3.0)
    # 2 m ahead along psi = 0.7 rad and 0.5 m to the side: the lag is 2 m
    psi = 0.7
    t, n = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
    assert along_track_lag(own, own + 2.0 * t + 0.5 * n, psi) == pytest.approx(2.0, abs=1e-12)
    assert along_track_lag(own, own - 1.5 * t - 0.5 * n, psi) == pytest.approx(-1.5, abs=1e-12)


def test_speed_boost_is_gain_times_lag_clipped_to_zero_and_the_cap() -> None:
    assert speed_boost(0.4, 1.5, 1.0) == pytest.approx(0.6)  # behind: 1.5 * 0.4
    assert speed_boost(-0.4, 1.5, 1.0) == 0.0  # ahead of the leader: no boost, never a brake
    assert speed_boost(2.0, 1.5, 1.0) == 1.0  # 3.0 capped at 1.0
    assert speed_boost(0.3, 2.0, 5.0) == pytest.approx(0.6)


# ----------------------------------------------------------------- reference states


def test_reference_states_read_the_track_at_the_indices() -> None:
    track = straight_track(speed=np.linspace(0.5, 3.4, 30))
    idx = np.array([3, 4, 6])
    ref = reference_states(track, idx, heading=0.0, boost=0.0, v_max=5.0)
    np.testing.assert_allclose(ref[:, 0], [0.3, 0.4, 0.6])
    np.testing.assert_allclose(ref[:, 1], 2.0)
    np.testing.assert_allclose(ref[:, 2], 0.0)
    np.testing.assert_allclose(ref[:, 3], [0.8, 0.9, 1.1])  # 0.5 + 0.1 * index


def test_reference_speed_boost_is_capped_by_the_speed_cap_and_v_max() -> None:
    speed = np.array([1.0, 2.0, 3.0, 1.0, 4.0])
    cap = np.array([1.2, 5.0, 2.0, 5.0, 5.0])
    track = straight_track(5, speed=speed, cap=cap)
    ref = reference_states(track, np.arange(5), 0.0, boost=0.5, v_max=4.2)
    # 1.5 capped at 1.2; 2.5; 3.0 above its cap 2.0 keeps 3.0 (a boost never lowers a target);
    # 1.5; 4.5 capped by v_max 4.2
    np.testing.assert_allclose(ref[:, 3], [1.2, 2.5, 3.0, 1.5, 4.2])
    # no boost: the profile itself, only v_max applies
    np.testing.assert_allclose(reference_states(track, np.arange(5), 0.0, 0.0, 3.5)[:, 3],
                               [1.0, 2.0, 3.0, 1.0, 3.5])


@pytest.mark.parametrize(
    ("heading", "turns"),
    [(0.1, 0), (0.1 + 2 * np.pi, 1), (0.1 - 4 * np.pi, -2), (0.1 + np.pi - 0.01, 0), (0.1 - np.pi + 0.01, 0),
     (0.1 + np.pi + 0.01, 1)],
)
def test_reference_heading_is_unwrapped_within_pi_of_the_robot(heading: float, turns: int) -> None:
    """The whole reference yaw moves by the 2 pi multiple that brings its first sample within pi."""
    yaw = np.linspace(0.1, 0.5, 30)
    track = straight_track(yaw=yaw)
    idx = np.array([0, 2, 4])
    ref = reference_states(track, idx, heading, 0.0, 5.0)
    np.testing.assert_allclose(ref[:, 2], yaw[idx] + 2 * np.pi * turns, rtol=0, atol=1e-12)
    assert abs(ref[0, 2] - heading) <= np.pi


# ----------------------------------------------------------------- progress


def test_progress_index_searches_ahead_of_the_last_sample_only() -> None:
    track = straight_track(40)
    # the point sits on sample 3, but the search starts at 5: it never goes back
    assert progress_index(track, np.array([0.3, 2.0]), last=5, window=10) == 5
    # the point sits on sample 25, the window reaches 5 + 10 = 15 at most
    assert progress_index(track, np.array([2.5, 2.0]), last=5, window=10) == 15
    # within the window: the nearest sample (2.5 m off the path sideways changes nothing)
    assert progress_index(track, np.array([1.21, 4.5]), last=5, window=10) == 12
    # the window is clipped at the goal sample
    assert progress_index(track, np.array([9.0, 2.0]), last=35, window=10) == 39
