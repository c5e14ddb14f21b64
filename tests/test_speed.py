"""Speed profile (eq. 19): hand-computed values, floor, end taper, braking limit, stop cap."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.settings.schema import SpeedSettings
from formation_mpc.world.speed import braking_limited, speed_profile, stop_cap


def bare(**changes: float) -> SpeedSettings:
    """Eq. 19 alone: no floor, no taper, no braking limit, unless asked for."""
    base = {"cruise": 3.0, "k_curv": 0.5, "epsilon": 1e-4, "min_speed": 0.0, "taper_samples": 0,
            "max_decel": 0.0}
    base.update(changes)
    return SpeedSettings(**base)


def test_eq19_on_hand_picked_curvatures() -> None:
    # the last sample is the path end (speed 0 without a taper); it is left out of the check
    kappa = np.array([0.0, 0.1, 0.25, 1.0, -1.0, -2.0, 10.0, 0.0])
    v = speed_profile(kappa, bare())
    expected = [3.0, 3.0, 0.5 / 0.2501, 0.5 / 1.0001, 0.5 / 1.0001, 0.5 / 2.0001, 0.5 / 10.0001]
    np.testing.assert_allclose(v[:-1], expected, rtol=1e-14)
    assert v[-1] == 0.0
    # the curvature's sign does not matter
    np.testing.assert_array_equal(v[:-1], speed_profile(-kappa, bare())[:-1])


def test_floor_raises_slow_samples_only() -> None:
    kappa = np.array([0.0, 0.5, 1.0, 2.0, 10.0, 0.0])
    raw = speed_profile(kappa, bare())
    floored = speed_profile(kappa, bare(min_speed=0.5))
    np.testing.assert_allclose(floored[:-1], np.maximum(raw[:-1], 0.5), rtol=0, atol=0)
    assert floored[3] == 0.5 and floored[4] == 0.5
    assert floored[1] == pytest.approx(0.5 / 0.5001)


def test_cosine_taper_reaches_zero_monotonically() -> None:
    n = 10
    v = speed_profile(np.zeros(30), bare(taper_samples=n))
    np.testing.assert_array_equal(v[: -(n + 1)], 3.0)
    tail = v[-(n + 1):]
    assert tail[0] == pytest.approx(3.0)
    assert tail[-1] == 0.0
    assert np.all(np.diff(tail) < 0)
    # halfway down the ramp the cosine factor is 0.5 (cos(pi / 2) = 0)
    assert tail[n // 2] == pytest.approx(1.5, abs=1e-12)
    # a quarter of the way: 0.5 (1 - cos(3 pi / 4))
    assert tail[n // 4] == pytest.approx(3.0 * 0.5 * (1 - np.cos(np.pi * (n - n // 4) / n)), abs=1e-12)


def test_taper_longer_than_path_is_shortened() -> None:
    v = speed_profile(np.zeros(4), bare(taper_samples=10))
    np.testing.assert_allclose(v, 3.0 * 0.5 * (1 - np.cos(np.pi * np.array([3, 2, 1, 0]) / 3)), atol=1e-12)


@pytest.mark.parametrize("decel", [0.5, 2.0, 5.0])
def test_braking_limit_never_needs_harder_braking(decel: float) -> None:
    ds = 0.1
    rng = np.random.default_rng(int(decel * 10))
    kappa = np.concatenate([np.zeros(40), rng.uniform(0.0, 3.0, 60), np.zeros(40)])
    s = np.arange(kappa.size) * ds
    unlimited = speed_profile(kappa, bare(min_speed=0.5, taper_samples=10))
    v = speed_profile(kappa, bare(min_speed=0.5, taper_samples=10, max_decel=decel), s)
    assert np.all(v <= unlimited)
    assert v[-1] == 0.0
    # v_i^2 - v_{i+1}^2 = 2 b ds at most: braking at b from v_i reaches v_{i+1} within ds
    assert np.all(v[:-1] ** 2 - v[1:] ** 2 <= 2 * decel * ds + 1e-12)
    # and the profile is lowered no more than needed: where it was lowered, braking is tight
    lowered = v[:-1] < unlimited[:-1]
    assert lowered.any()
    np.testing.assert_allclose(v[:-1][lowered] ** 2 - v[1:][lowered] ** 2, 2 * decel * ds, rtol=1e-9)


def test_braking_limited_hand_computed() -> None:
    out = braking_limited(np.array([5.0, 5.0, 5.0, 0.0]), np.array([0.0, 1.0, 2.0, 3.0]), 2.0)
    np.testing.assert_allclose(out, [np.sqrt(12.0), np.sqrt(8.0), 2.0, 0.0], rtol=1e-14)
    # uneven spacing
    out = braking_limited(np.array([9.0, 1.0]), np.array([0.0, 4.0]), 1.0)
    assert out[0] == pytest.approx(3.0)


def test_braking_limit_off_without_arc_length() -> None:
    kappa = np.zeros(20)
    limited = bare(taper_samples=3, max_decel=0.1)
    np.testing.assert_array_equal(speed_profile(kappa, limited), speed_profile(kappa, bare(taper_samples=3)))


def test_stop_cap() -> None:
    s = np.array([0.0, 1.0, 5.5, 5.75, 6.0])
    cap = stop_cap(s, 2.0, 3.0)
    # sqrt(2 b (L - s)) = sqrt(24), sqrt(20), sqrt(2), 1, 0, capped at 3
    np.testing.assert_allclose(cap, [3.0, 3.0, np.sqrt(2.0), 1.0, 0.0], rtol=1e-14)
    np.testing.assert_array_equal(stop_cap(s, 0.0, 3.0), 3.0)
    np.testing.assert_array_equal(stop_cap(s, -1.0, 4.0), 4.0)
