"""The memoized path and speed tables: equal to computing them afresh, never shared, never stale."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from formation_mpc.errors import InputError
from formation_mpc.settings.schema import paper_config
from formation_mpc.world import path as path_module
from formation_mpc.world import speed as speed_module
from formation_mpc.world.memo import pure_cache
from formation_mpc.world.path import polyline_stray, spline_path
from formation_mpc.world.scenarios import PathWarning, build_scenario, builtin_waypoints, checked_waypoints
from formation_mpc.world.speed import braking_limited

WIGGLE = np.array([(0, 0), (5, 0), (5.05, 0), (5.1, 0.02), (10, 0)], dtype=float)


def test_a_cached_spline_equals_the_one_computed_afresh_bit_for_bit() -> None:
    for name in ("straight", "turn", "curved", "composite"):
        for sampling in ("arc-length", "parameter"):
            waypoints = builtin_waypoints(name)
            fresh = path_module._spline_samples.__wrapped__(
                waypoints, 0.1, "natural", 170.0, 200_000, 1e-6, sampling
            )
            for _ in range(2):  # a miss, then a hit
                got = spline_path(waypoints, 0.1, "natural", sampling=sampling)
                for a, b in zip((got.x, got.y, got.yaw, got.curvature, got.s), fresh, strict=True):
                    assert a.tobytes() == b.tobytes()


def test_a_caller_that_writes_into_a_result_does_not_change_the_next_one() -> None:
    waypoints = builtin_waypoints("curved")
    first = spline_path(waypoints, 0.1)
    keep = first.x.copy()
    first.x[:] = -1.0
    assert first.x.flags.writeable
    again = spline_path(waypoints, 0.1)
    assert np.array_equal(again.x, keep)
    assert again.x is not first.x


def test_a_caller_that_changes_its_waypoints_afterwards_gets_the_new_path() -> None:
    waypoints = builtin_waypoints("curved")
    before = spline_path(waypoints, 0.1)
    waypoints[2, 1] = 1.0
    after = spline_path(waypoints, 0.1)
    assert not np.array_equal(before.y, after.y)
    fresh = path_module._spline_samples.__wrapped__(
        waypoints, 0.1, "natural", 170.0, 200_000, 1e-6, "arc-length"
    )
    assert after.y.tobytes() == fresh[1].tobytes()


def test_every_argument_is_part_of_the_key() -> None:
    waypoints = builtin_waypoints("turn")
    base = spline_path(waypoints, 0.1)
    assert len(spline_path(waypoints, 0.05)) != len(base)
    assert not np.array_equal(spline_path(waypoints, 0.1, "not-a-knot").yaw, base.yaw)
    assert len(spline_path(waypoints, 0.1, sampling="parameter")) != len(base) or not np.array_equal(
        spline_path(waypoints, 0.1, sampling="parameter").s, base.s
    )


def test_numbers_are_keyed_by_type_and_exact_value() -> None:
    calls = []

    @pure_cache(maxsize=8)
    def kind(value):
        calls.append(value)
        return np.atleast_1d(np.array(value, dtype=float)), type(value).__name__

    assert kind(1)[1] == "int" and kind(True)[1] == "bool" and kind(1.0)[1] == "float"
    assert np.signbit(kind(-0.0)[0][0]) and not np.signbit(kind(0.0)[0][0])
    assert len(calls) == 5
    kind(1.0)
    assert len(calls) == 5
    assert kind([1.0, 2.0])[1] == "list" and kind([1.0, 2.0])[1] == "list"  # no key: computed afresh
    assert len(calls) == 7 and kind.cache_info().currsize == 5


def test_a_call_that_raises_stores_nothing() -> None:
    calls = []

    @pure_cache(maxsize=8)
    def check(value):
        calls.append(value)
        raise InputError("bad")

    for _ in range(2):
        with pytest.raises(InputError):
            check(np.zeros(2))
    assert len(calls) == 2


def test_the_stored_arrays_are_read_only_and_inputs_are_not_kept_by_reference() -> None:
    @pure_cache(maxsize=8)
    def double(a):
        assert not a.flags.writeable
        return a * 2.0

    a = np.arange(3.0)
    out = double(a)
    assert out.flags.writeable
    a[0] = 10.0
    assert double(a)[0] == 20.0
    assert double.cache_info().misses == 2


def test_polyline_stray_and_braking_limit_equal_their_fresh_values() -> None:
    centerline = spline_path(WIGGLE, 0.1)
    for _ in range(2):
        distance, leg = polyline_stray(WIGGLE, centerline.points, 0.02)
        fresh = path_module._stray_tables.__wrapped__(WIGGLE, centerline.points, 0.02)
        assert distance.tobytes() == fresh[0].tobytes() and np.array_equal(leg, fresh[1])
    v = np.linspace(3.0, 0.0, 50)
    s = np.linspace(0.0, 5.0, 50)
    for _ in range(2):
        got = braking_limited(v, s, 2.0)
        assert got.tobytes() == speed_module._braking_limited.__wrapped__(v, s, 2.0).tobytes()
    assert not np.array_equal(braking_limited(v, s, 1.0), braking_limited(v, s, 2.0))


def test_path_warnings_are_raised_on_every_call_not_only_the_first() -> None:
    for _ in range(3):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            checked_waypoints(paper_config("single"), WIGGLE)
        assert sum(issubclass(w.category, PathWarning) and "strays" in str(w.message) for w in caught) == 1


def test_scenarios_built_twice_are_equal_and_independent() -> None:
    settings = paper_config("dual")
    first = build_scenario(settings, "curved")
    second = build_scenario(settings, "curved")
    for a, b in zip(first.tracks, second.tracks, strict=True):
        assert a.speed is not b.speed and a.path.x is not b.path.x
        assert np.array_equal(a.speed, b.speed) and np.array_equal(a.path.x, b.path.x)
    first.tracks[0].speed[:] = 0.0
    assert build_scenario(settings, "curved").tracks[0].speed.tobytes() == second.tracks[0].speed.tobytes()


@pytest.mark.parametrize("offset_paths", ["lateral", "rigid", "lateral-full"])
@pytest.mark.parametrize("profile", ["own-path", "scripts"])
def test_built_tracks_equal_those_computed_afresh(offset_paths: str, profile: str) -> None:
    from dataclasses import replace

    from formation_mpc.world import scenarios

    base = paper_config("dual")
    settings = replace(
        base,
        formation=replace(base.formation, offset_paths=offset_paths),
        speed=replace(base.speed, profile=profile),
    )
    for _ in range(2):
        built = build_scenario(settings, "turn")
        fresh = scenarios._track_tables.__wrapped__(
            builtin_waypoints("turn"), replace(settings.path, ds=0.1, spline_bc="natural"),
            built.formation.offsets, offset_paths, settings.speed, settings.limits.v_max,
        )
        for track, (own, speed, yaw, kappa, cap) in zip(built.tracks, fresh, strict=True):
            path = track.path
            for a, b in zip((path.x, path.y, path.yaw, path.curvature, path.s), own, strict=True):
                assert a.tobytes() == b.tobytes()
            for a, b in ((track.speed, speed), (track.center_yaw, yaw), (track.center_curvature, kappa),
                         (track.speed_cap, cap)):
                assert a.tobytes() == b.tobytes()


def test_a_settings_section_is_keyed_by_its_fields() -> None:
    from dataclasses import replace

    base = paper_config("single")
    slow = replace(base, speed=replace(base.speed, cruise=1.0))
    fast_tracks = build_scenario(base, "straight").tracks
    slow_tracks = build_scenario(slow, "straight").tracks
    assert slow_tracks[0].speed.max() == 1.0 and fast_tracks[0].speed.max() > 1.0


def test_bad_waypoints_raise_the_same_error_every_time_and_are_not_stored() -> None:
    before = path_module._spline_samples.cache_info().currsize
    for _ in range(2):
        with pytest.raises(InputError, match="doubles back"):
            spline_path(np.array([(0.0, 0.0), (5.0, 0.0), (0.0, 0.1)]), 0.1)
        with pytest.raises(InputError, match="path.ds"):
            spline_path(builtin_waypoints("turn"), -0.1)
    assert path_module._spline_samples.cache_info().currsize == before
    straight = builtin_waypoints("straight")
    assert len(spline_path(straight, 0.1)) == 201
    with pytest.raises(InputError, match="more than 100 samples"):  # the limit is part of the key
        spline_path(straight, 0.1, max_samples=100)


def loop_sharp_turns(path, radius_m: float) -> list:
    """The stretches of sharp_turns found sample by sample (its former loop), the oracle."""
    kappa = path.curvature
    sign = np.where(kappa > 1.0 / radius_m, 1, np.where(kappa < -1.0 / radius_m, -1, 0))
    out, start = [], None
    for k in range(len(sign) + 1):
        current = sign[k] if k < len(sign) else 0
        if start is not None and current != sign[start]:
            ds = np.diff(path.s[start : k + 1]) if k < len(sign) else np.diff(path.s[start:k])
            out.append((start, k - 1, float(np.sum(kappa[start : start + ds.size] * ds))))
            start = None
        if start is None and current != 0:
            start = k
    return out


def test_sharp_turns_are_the_stretches_found_sample_by_sample() -> None:
    from formation_mpc.world.path import Path, sharp_turns

    rng = np.random.default_rng(3)
    paths = [spline_path(builtin_waypoints(n), 0.1) for n in ("straight", "turn", "curved", "composite")]
    for _ in range(200):
        n = int(rng.integers(1, 60))
        kappa = rng.choice([-3.0, -0.5, 0.0, 0.5, 3.0], n) * rng.uniform(0.5, 2.0, n)
        s = np.cumsum(rng.uniform(0.05, 0.2, n))
        zeros = np.zeros(n)
        paths.append(Path(x=zeros, y=zeros, yaw=zeros, curvature=kappa, s=s))
    found = 0
    for path in paths:
        for radius in (0.4, 1.0, 2.5, 10.0):
            got = sharp_turns(path, radius)
            assert got == loop_sharp_turns(path, radius)
            found += len(got)
    assert found > 100


def test_scenario_warnings_are_raised_on_every_build_and_before_the_error_they_precede() -> None:
    from dataclasses import replace

    from formation_mpc.world.scenarios import FormationWarning

    base = paper_config("single")
    close = replace(base, formation=replace(base.formation, spacing=0.32))  # 2 r = 0.3 <= 0.32 < 0.35
    for _ in range(3):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            build_scenario(close, WIGGLE)
        kinds = [w.category for w in caught]
        assert kinds.count(FormationWarning) == 1 and kinds.count(PathWarning) == 1
        assert kinds.index(FormationWarning) < kinds.index(PathWarning)
    short = np.array([(0.0, 0.0), (0.2, 0.0)])
    for _ in range(2):  # the path is refused after the formation's warning, each time
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with pytest.raises(InputError, match="too short for a formation"):
                build_scenario(close, short)
        assert [w.category for w in caught] == [FormationWarning]


def test_a_bad_spline_is_named_before_a_bad_formation_as_the_checks_run() -> None:
    from dataclasses import replace

    base = paper_config("single")
    both = replace(base, formation=replace(base.formation, shape="grid:1x1:0.5"))
    for _ in range(2):
        with pytest.raises(InputError, match="doubles back"):
            build_scenario(both, np.array([(0.0, 0.0), (5.0, 0.0), (0.0, 0.1)]))
        with pytest.raises(InputError, match="at least 2 robots"):
            build_scenario(both, "straight")


def test_settings_given_to_simulate_are_still_checked() -> None:
    from dataclasses import replace

    from formation_mpc.api import simulate

    base = paper_config("single")
    bad = replace(base, limits=replace(base.limits, v_max=-1.0))
    for _ in range(2):
        with pytest.raises(InputError, match="limits.v_max"):
            simulate(settings=bad, duration_s=0.1)
