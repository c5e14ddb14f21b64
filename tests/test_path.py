"""Spline paths against geometry known in closed form: circles, lines, hand-computed distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from formation_mpc.errors import InputError
from formation_mpc.world.path import Path, distance_to_polyline, nearest_index, spline_path
from formation_mpc.world.scenarios import builtin_waypoints

RADIUS = 5.0
DS = 0.1
N_WAYPOINTS = 73
ARC = 1.5 * np.pi  # 270 degrees of a counter-clockwise circle


@pytest.fixture(scope="module")
def circle() -> tuple[Path, float, np.ndarray]:
    """Spline through 73 waypoints on a CCW circle of radius 5 m, the knot spacing, interior mask.

    A cubic spline's second derivative is off by about ``h^2 f'''' / 12``; for a
    circle parametrized by chord length ``h`` (close to arc length) that is a
    relative curvature error of ``(h / R)^2 / 12``. The natural end condition
    forces zero curvature at both ends; that error decays by ``2 - sqrt(3)``
    (about 0.27) per knot, so 8 knots from each end it is below ``3e-5``:
    samples closer to the ends are excluded.
    """
    phi = np.linspace(0.0, ARC, N_WAYPOINTS)
    pts = np.column_stack([RADIUS * np.cos(phi), RADIUS * np.sin(phi)])
    path = spline_path(pts, DS)
    h = 2 * RADIUS * np.sin(phi[1] / 2)
    angle = np.unwrap(np.arctan2(path.y, path.x))
    margin = 8 * phi[1]
    interior = (angle > margin) & (angle < ARC - margin)
    assert interior.sum() > 100
    return path, h, interior


def test_circle_curvature_is_inverse_radius(circle: tuple[Path, float, np.ndarray]) -> None:
    path, h, interior = circle
    tolerance = 2 * (h / RADIUS) ** 2 / 12  # twice the leading error term
    assert tolerance < 1e-3
    np.testing.assert_allclose(path.curvature[interior] * RADIUS, 1.0, rtol=0, atol=tolerance)
    np.testing.assert_allclose(np.hypot(path.x, path.y)[interior], RADIUS, rtol=0, atol=1e-5)


def test_circle_samples_are_ds_apart_in_arc_length(circle: tuple[Path, float, np.ndarray]) -> None:
    path, _, interior = circle
    arc = RADIUS * np.unwrap(np.arctan2(path.y, path.x))
    steps = np.diff(arc)[interior[:-1]]
    np.testing.assert_allclose(steps, DS, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.diff(path.s)[:-1], DS, rtol=0, atol=1e-12)
    assert path.length == pytest.approx(RADIUS * ARC, rel=1e-5)


def test_circle_yaw_is_the_tangent(circle: tuple[Path, float, np.ndarray]) -> None:
    path, _, interior = circle
    angle = np.unwrap(np.arctan2(path.y, path.x))
    np.testing.assert_allclose(path.yaw[interior], angle[interior] + np.pi / 2, rtol=0, atol=1e-4)


@pytest.mark.parametrize("lateral", [0.5, -0.5, 1.0, -1.0])
def test_circle_offset_radius_and_curvature(circle: tuple[Path, float, np.ndarray], lateral: float) -> None:
    path, h, interior = circle
    offset = path.offset(lateral)
    radius = RADIUS - lateral  # left of a CCW circle is inward
    np.testing.assert_allclose(np.hypot(offset.x, offset.y)[interior], radius, rtol=0, atol=1e-5)
    # the centerline's relative curvature error, amplified by R / (R - |d|) at most
    tolerance = 2 * (h / RADIUS) ** 2 / 12 * RADIUS / (RADIUS - abs(lateral))
    np.testing.assert_allclose(offset.curvature[interior] * radius, 1.0, rtol=0, atol=tolerance)
    np.testing.assert_array_equal(offset.yaw, path.yaw)
    # the offset's arc length scales with its radius
    assert offset.s[interior][-1] - offset.s[interior][0] == pytest.approx(
        (path.s[interior][-1] - path.s[interior][0]) * radius / RADIUS, rel=1e-4
    )


def test_straight_line_is_exact() -> None:
    path = spline_path(np.array([[0.0, 0.0], [3.0, 0.0], [10.0, 0.0], [12.5, 0.0]]), DS)
    np.testing.assert_array_equal(path.y, 0.0)
    np.testing.assert_array_equal(path.yaw, 0.0)
    np.testing.assert_array_equal(path.curvature, 0.0)
    np.testing.assert_allclose(path.x, path.s, atol=1e-9)
    assert path.x[-1] == pytest.approx(12.5, abs=1e-9)
    assert len(path) == 126


def test_yaw_is_continuous_on_a_spiral_that_turns_more_than_two_pi() -> None:
    phi = np.linspace(0.0, 5 * np.pi, 120)
    radius = 2.0 + 0.4 * phi
    pts = np.column_stack([radius * np.cos(phi), radius * np.sin(phi)])
    path = spline_path(pts, DS)
    assert path.yaw[-1] - path.yaw[0] > 4 * np.pi
    assert np.max(np.abs(np.diff(path.yaw))) < np.pi / 2
    # and each yaw points along the chord to the next sample
    chord = np.arctan2(np.diff(path.y), np.diff(path.x))
    gap = np.angle(np.exp(1j * (chord - path.yaw[:-1])))
    assert np.max(np.abs(gap)) < 0.05


def test_nearest_index_never_looks_back_and_stays_in_window() -> None:
    path = spline_path(np.array([[0.0, 0.0], [20.0, 0.0]]), DS)
    start, window = 50, 10
    # a point at sample 20 (behind the start): the answer is the start itself
    assert nearest_index(path, np.array([2.0, 0.0]), start, window) == start
    # a point far ahead: the answer is the end of the window
    assert nearest_index(path, np.array([15.0, 0.3]), start, window) == start + window
    # a point inside the window: the true nearest sample
    assert nearest_index(path, np.array([5.53, -0.2]), start, window) == 55
    # the window is clipped at the path end
    last = len(path) - 1
    assert nearest_index(path, np.array([30.0, 0.0]), last - 3, window) == last


def test_nearest_index_matches_brute_force_on_a_curve() -> None:
    path = spline_path(builtin_waypoints("curved"), DS)
    rng = np.random.default_rng(3)
    for _ in range(50):
        start = int(rng.integers(0, len(path) - 1))
        window = int(rng.integers(1, 30))
        point = np.array([rng.uniform(-1, 21), rng.uniform(-1, 3)])
        got = nearest_index(path, point, start, window)
        stop = min(len(path), start + window + 1)
        brute = start + int(np.argmin(np.hypot(path.x[start:stop] - point[0], path.y[start:stop] - point[1])))
        assert start <= got <= min(start + window, len(path) - 1)
        assert got == brute


def test_distance_to_polyline_hand_computed() -> None:
    # an L: (0,0) -> (10,0) -> (10,10), samples only at the corners
    z = np.zeros(3)
    path = Path(x=np.array([0.0, 10.0, 10.0]), y=np.array([0.0, 0.0, 10.0]), yaw=z, curvature=z, s=z)
    points = np.array(
        [
            [3.0, 4.0],  # above the first leg: 4
            [-3.0, 4.0],  # beyond its start: 5 to (0, 0)
            [12.0, 5.0],  # right of the second leg: 2
            [13.0, 14.0],  # beyond its end: 5 to (10, 10)
            [9.0, 1.0],  # inside the corner, 1 from both legs
            [5.0, 0.0],  # on the path
        ]
    )
    np.testing.assert_allclose(distance_to_polyline(path, points), [4.0, 5.0, 2.0, 5.0, 1.0, 0.0], atol=1e-12)


def test_distance_to_densely_sampled_circle() -> None:
    phi = np.linspace(0.0, 2 * np.pi, 2001)
    z = np.zeros_like(phi)
    path = Path(x=3 * np.cos(phi), y=3 * np.sin(phi), yaw=z, curvature=z, s=z)
    points = np.array([[0.0, 0.0], [1.0, 1.0], [4.0, 0.0], [0.0, -5.0]])
    expected = np.abs(np.hypot(points[:, 0], points[:, 1]) - 3.0)
    # chord sag of the polyline: R (1 - cos(dphi / 2)) ~ 1.2e-5 m
    np.testing.assert_allclose(distance_to_polyline(path, points), expected, atol=2e-5)


def test_turn_path_end_yaw_depends_on_boundary_condition() -> None:
    waypoints = builtin_waypoints("turn")
    natural = spline_path(waypoints, DS, "natural")
    not_a_knot = spline_path(waypoints, DS, "not-a-knot")
    assert abs(natural.yaw[-1] - np.pi / 2) < 0.1
    assert abs(not_a_knot.yaw[-1] - np.pi / 2) > 0.1
    np.testing.assert_allclose([natural.x[-1], natural.y[-1]], [15.0, 5.0], atol=1e-9)


@pytest.mark.parametrize(
    "waypoints",
    [
        np.array([[0.0, 0.0]]),
        np.array([[0.0, 0.0], [0.0, 0.0]]),
        np.array([[0.0, 0.0], [1.0, np.nan]]),
        np.zeros((3, 3)),
    ],
)
def test_degenerate_waypoints_raise_input_error(waypoints: np.ndarray) -> None:
    with pytest.raises(InputError, match="waypoints"):
        spline_path(waypoints, DS)


@st.composite
def waypoint_sets(draw: st.DrawFn) -> np.ndarray:
    """3-8 waypoints, 1-3 m apart, each turning at most 1.5 rad from the last leg."""
    count = draw(st.integers(3, 8))
    lengths = draw(st.lists(st.floats(1.0, 3.0), min_size=count - 1, max_size=count - 1))
    turns = draw(st.lists(st.floats(-1.5, 1.5), min_size=count - 1, max_size=count - 1))
    heading0 = draw(st.floats(-np.pi, np.pi))
    headings = heading0 + np.cumsum(turns)
    steps = np.column_stack([np.cos(headings), np.sin(headings)]) * np.array(lengths)[:, None]
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


HOOKING = np.array([[0.0, 0.0], [2.0, 0.0], [2.87758256, -0.47942554], [2.46143573, -1.38872297],
                    [2.04528889, -2.29802039], [1.62914205, -3.20731782], [1.21299522, -4.11661525]])
"""Waypoints (a sharp second turn after a long first leg) whose not-a-knot spline hooks at the start."""


def test_a_spline_that_hooks_is_refused_and_the_natural_one_is_not() -> None:
    with pytest.raises(InputError, match="cusp or a loop.*natural spline"):
        spline_path(HOOKING, DS, "not-a-knot")
    path = spline_path(HOOKING, DS, "natural")
    assert np.max(np.abs(np.diff(path.yaw))) < np.pi / 2


@settings(max_examples=60, deadline=None)
@given(waypoint_sets(), st.sampled_from(["natural", "not-a-knot"]))
def test_random_waypoints_give_evenly_spaced_continuous_paths(waypoints: np.ndarray, bc: str) -> None:
    try:
        path = spline_path(waypoints, DS, bc)
    except InputError as err:  # a spline that hooks or loops is refused, saying so (the test above)
        assert "cusp or a loop" in str(err)
        assume(False)
    steps = np.diff(path.s)
    assert np.all(steps > 0)
    np.testing.assert_allclose(steps[:-1], DS, rtol=0, atol=1e-12)
    assert steps[-1] <= DS + 1e-12
    np.testing.assert_allclose(path.points[[0, -1]], waypoints[[0, -1]], atol=1e-9)
    # arc length checked independently: the polyline through the same spline sampled 100
    # times finer (its chords are within (kappa ds / 100)^2 / 24 of their arcs) measures
    # the arc between consecutive samples. The samples' arc length comes from trapezoid
    # quadrature on a grid 20 times finer than ds; that is good to a few 1e-5 m, so the
    # tolerance is ds / 1000 (sampling by spline parameter instead would be off by far more).
    fine = spline_path(waypoints, DS / 100, bc)
    fine_arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(fine.x), np.diff(fine.y)))])
    marks = np.append(np.arange(len(path) - 1) * 100, len(fine) - 1)
    np.testing.assert_allclose(np.diff(fine_arc[marks]), steps, rtol=0, atol=DS / 1000)
    chord = np.hypot(np.diff(path.x), np.diff(path.y))
    assert np.all(chord <= steps + DS / 1000)
    assert np.max(np.abs(np.diff(path.yaw))) < np.pi / 2
    direction = np.arctan2(np.diff(path.y), np.diff(path.x))
    gap = np.angle(np.exp(1j * (direction - path.yaw[:-1])))
    assert np.max(np.abs(gap)) < np.pi / 2


def test_distance_to_a_one_sample_path_is_the_distance_to_that_point() -> None:
    one = Path(x=np.array([1.0]), y=np.array([2.0]), yaw=np.zeros(1), curvature=np.zeros(1), s=np.zeros(1))
    np.testing.assert_allclose(distance_to_polyline(one, np.array([[4.0, 6.0], [1.0, 2.0]])), [5.0, 0.0])
    zeros = np.zeros(2)
    two = Path(x=np.array([0.0, 2.0]), y=zeros, yaw=zeros, curvature=zeros, s=np.array([0, 2.0]))
    np.testing.assert_allclose(distance_to_polyline(two, np.array([[1.0, 3.0], [3.0, 0.0], [-1.0, -1.0]])),
                               [3.0, 1.0, np.sqrt(2.0)])


def loop_distance_to_polyline(path: Path, points: np.ndarray) -> np.ndarray:
    """distance_to_polyline's former loop, segment before then after the nearest sample: the oracle."""
    from scipy.spatial import cKDTree

    samples = path.points
    _, idx = cKDTree(samples).query(points)
    best = np.full(len(points), np.inf)
    for offset in (-1, 0):
        seg = np.clip(idx + offset, 0, len(samples) - 2)
        a, b = samples[seg], samples[seg + 1]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", points - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(points - (a + t[:, None] * ab)).T))
    return best


def test_distance_to_polyline_equals_its_loop_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for name in ("straight", "turn", "curved", "composite"):
        path = spline_path(builtin_waypoints(name), 0.1)
        for scale in (0.01, 0.5, 20.0):
            points = path.points[rng.integers(0, len(path), 300)] + rng.normal(0.0, scale, (300, 2))
            points[:3] = path.points[[0, 1, -1]]
            want = loop_distance_to_polyline(path, points)
            assert distance_to_polyline(path, points).tobytes() == want.tobytes()
