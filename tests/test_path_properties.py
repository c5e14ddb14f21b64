"""Path building on arbitrary waypoints: a clear InputError or a valid path, never anything else.

Random waypoints include the awkward cases on purpose: repeated and nearly
repeated points, reversals, tight zigzags, points far apart and very close
together. Whatever comes in, ``spline_path`` either raises
:class:`~formation_mpc.errors.InputError` naming the waypoints (or the
sample spacing) or returns a path with finite samples, strictly increasing
arc length at most ``ds`` apart, the first and last waypoint as its ends,
and a yaw that turns by less than 90 degrees between consecutive samples and
points along the path (never backwards along a chord).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from formation_mpc.errors import InputError
from formation_mpc.world.path import spline_path
from formation_mpc.world.scenarios import WaypointWarning, clean_waypoints

coordinate = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@st.composite
def awkward_waypoints(draw: st.DrawFn) -> np.ndarray:
    """2-8 waypoints; some repeat the one before exactly, some sit a hair (1e-9..1e-3 m) from it."""
    first = (draw(coordinate), draw(coordinate))
    points = [first]
    for _ in range(draw(st.integers(1, 7))):
        kind = draw(st.sampled_from(["free", "free", "free", "repeat", "near"]))
        last = points[-1]
        if kind == "repeat":
            points.append(last)
        elif kind == "near":
            eps = draw(st.floats(1e-9, 1e-3))
            angle = draw(st.floats(-np.pi, np.pi))
            points.append((last[0] + eps * np.cos(angle), last[1] + eps * np.sin(angle)))
        else:
            points.append((draw(coordinate), draw(coordinate)))
    return np.array(points, dtype=float)


def assert_valid_path(path, waypoints: np.ndarray, ds: float) -> None:
    arrays = (path.x, path.y, path.yaw, path.curvature, path.s)
    assert len({a.shape for a in arrays}) == 1 and path.x.ndim == 1
    assert len(path) >= 2
    for a in arrays:
        assert np.all(np.isfinite(a))
    assert path.s[0] == 0.0
    steps = np.diff(path.s)
    assert np.all(steps > 0)
    assert np.all(steps <= ds * (1 + 1e-9))
    # the last sample is the last waypoint, except that spline_path merges a final step shorter
    # than 1e-6 ds into the one before, so the path may end up to 1e-6 ds short of it
    np.testing.assert_allclose(path.points[0], waypoints[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(path.points[-1], waypoints[-1], rtol=0, atol=1e-6 * ds + 1e-9)
    # continuous yaw: less than a quarter turn between samples, no 2 pi jumps
    assert np.max(np.abs(np.diff(path.yaw))) < np.pi / 2
    # the yaw points along the path: every chord runs within 90 degrees of the yaw at its start
    chord = np.arctan2(np.diff(path.y), np.diff(path.x))
    off = np.angle(np.exp(1j * (chord - path.yaw[:-1])))
    assert np.max(np.abs(off)) < np.pi / 2


@settings(max_examples=150, deadline=None)
@given(
    awkward_waypoints(),
    st.sampled_from([0.05, 0.1, 0.5]),
    st.sampled_from(["natural", "not-a-knot"]),
)
def test_spline_path_gives_an_input_error_or_a_valid_path(waypoints: np.ndarray, ds: float, bc: str) -> None:
    try:
        path = spline_path(waypoints, ds, bc)
    except InputError as exc:
        assert str(exc).startswith(("waypoints: ", "path.ds: ")), str(exc)
        event("refused")
        return
    assert_valid_path(path, waypoints, ds)


@settings(max_examples=150, deadline=None)
@given(awkward_waypoints(), st.sampled_from([0.1, 0.5]))
def test_cleaned_waypoints_give_an_input_error_or_a_valid_path(waypoints: np.ndarray, ds: float) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", WaypointWarning)
        try:
            cleaned = clean_waypoints(waypoints)
        except InputError as exc:
            # the message names the waypoints or the waypoint that was refused
            assert str(exc).startswith("waypoint"), str(exc)
            event("refused by clean_waypoints")
            return
    try:
        path = spline_path(cleaned, ds)
    except InputError as exc:
        assert str(exc).startswith("waypoints: "), str(exc)
        return
    assert_valid_path(path, cleaned, ds)


@settings(max_examples=100, deadline=None)
@given(awkward_waypoints())
def test_cleaning_drops_exactly_the_consecutive_repeats(waypoints: np.ndarray) -> None:
    repeats = int(np.sum(np.all(waypoints[1:] == waypoints[:-1], axis=1)))
    assume(len(waypoints) - repeats >= 2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", WaypointWarning)
        try:
            cleaned = clean_waypoints(waypoints, max_turn_deg=180.0)
        except InputError as exc:
            raise AssertionError(f"refused {waypoints.tolist()}: {exc}") from None
    assert len(cleaned) == len(waypoints) - repeats
    assert sum(issubclass(w.category, WaypointWarning) for w in caught) == repeats
    assert not np.any(np.all(cleaned[1:] == cleaned[:-1], axis=1))
    # what is left is the input with the repeats removed, in order
    keep = np.concatenate([[True], ~np.all(waypoints[1:] == waypoints[:-1], axis=1)])
    np.testing.assert_array_equal(cleaned, waypoints[keep])


@st.composite
def gentle_waypoints(draw: st.DrawFn) -> np.ndarray:
    """3-8 waypoints, legs 1-5 m, each turning by at most 60 degrees: an ordinary warehouse route."""
    count = draw(st.integers(3, 8))
    legs = np.array(draw(st.lists(st.floats(1.0, 5.0), min_size=count - 1, max_size=count - 1)))
    turns = np.array(draw(st.lists(st.floats(-np.pi / 3, np.pi / 3), min_size=count - 1, max_size=count - 1)))
    heading = draw(st.floats(-np.pi, np.pi)) + np.cumsum(turns)
    steps = np.column_stack([np.cos(heading), np.sin(heading)]) * legs[:, None]
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


@settings(max_examples=100, deadline=None)
@given(gentle_waypoints())
def test_ordinary_routes_are_never_refused(waypoints: np.ndarray) -> None:
    # with the default natural spline; scipy's not-a-knot may hook the last leg back on such
    # routes, e.g. (0,0) (1,0) .. (4,0) (4.54,0.84) (4.75,3.83), and is rightly refused there
    with warnings.catch_warnings():
        warnings.simplefilter("error", WaypointWarning)
        cleaned = clean_waypoints(waypoints)
    path = spline_path(cleaned, 0.1, "natural")
    assert_valid_path(path, waypoints, 0.1)


def test_a_not_a_knot_hook_is_refused_and_the_natural_spline_is_not() -> None:
    waypoints = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0], [4.54030231, 0.84147098],
                          [4.75251391, 3.83395594]])
    assert_valid_path(spline_path(waypoints, 0.1, "natural"), waypoints, 0.1)
    with pytest.raises(InputError, match=r"the spline turns by \d+ deg within one sample near s = 8\.0"):
        spline_path(waypoints, 0.1, "not-a-knot")
