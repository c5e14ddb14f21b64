"""Reference paths: a cubic spline through waypoints, sampled by arc length.

A :class:`Path` holds samples ``x, y`` (m), ``yaw`` (rad, continuous: no
``2 pi`` jumps), signed ``curvature`` (1/m, positive turning left) and the
arc length ``s`` (m) of each sample. Offset paths keep the sample index of the
centerline they come from, so index ``i`` of every robot's path lies on the
same normal of the centerline.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_mpc.errors import InputError
from formation_mpc.world.memo import pure_cache


@dataclass(frozen=True)
class Path:
    """A sampled planar path.

    Attributes
    ----------
    x, y : ndarray, shape (N,)
        Sample positions (m).
    yaw : ndarray, shape (N,)
        Tangent direction, unwrapped (rad).
    curvature : ndarray, shape (N,)
        Signed curvature (1/m); positive where the path turns left.
    s : ndarray, shape (N,)
        Arc length from the first sample (m).
    """

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    curvature: np.ndarray
    s: np.ndarray

    def __len__(self) -> int:
        return int(self.x.size)

    @property
    def length(self) -> float:
        """Total arc length (m)."""
        return float(self.s[-1])

    @property
    def points(self) -> np.ndarray:
        """Sample positions as an (N, 2) array (m)."""
        return np.column_stack([self.x, self.y])

    def offset(self, lateral: float) -> Path:
        """The path shifted ``lateral`` metres to the left of its tangent.

        Sample ``i`` of the result lies on the normal through sample ``i``.
        Curvature of the offset curve is ``kappa / (1 - kappa * lateral)``.
        """
        nx, ny = -np.sin(self.yaw), np.cos(self.yaw)
        x = self.x + lateral * nx
        y = self.y + lateral * ny
        scale = 1.0 - self.curvature * lateral
        with np.errstate(divide="ignore", invalid="ignore"):
            curvature = np.where(np.abs(scale) > 1e-9, self.curvature / scale, np.inf)
        steps = np.hypot(np.diff(x), np.diff(y))
        s = np.concatenate([[0.0], np.cumsum(steps)])
        return Path(x=x, y=y, yaw=self.yaw.copy(), curvature=curvature, s=s)

    def truncated(self, last_index: int) -> Path:
        """The samples ``0 .. last_index`` of this path."""
        end = int(last_index) + 1
        return Path(self.x[:end], self.y[:end], self.yaw[:end], self.curvature[:end], self.s[:end])


def spline_path(
    waypoints: np.ndarray,
    ds: float = 0.1,
    bc_type: str = "natural",
    max_turn_deg: float = 170.0,
    max_samples: int = 200_000,
    min_leg_m: float = 1e-6,
    sampling: str = "arc-length",
) -> Path:
    """Cubic spline through ``waypoints``, resampled every ``ds`` metres of arc length.

    The spline is built over cumulative chord length (scipy ``CubicSpline``
    for ``x(t)`` and ``y(t)``), then its true arc length is integrated and
    inverted so the samples are ``ds`` apart along the curve (the last one is
    the final waypoint).

    Parameters
    ----------
    waypoints : ndarray, shape (n, 2)
        At least two distinct consecutive points (m).
    ds : float
        Sample spacing along the curve (m).
    bc_type : str
        Spline boundary condition (``"natural"`` or ``"not-a-knot"``).
    max_turn_deg : float
        Largest change of direction between consecutive waypoint segments
        (deg); a sharper one doubles the path back on itself.
    max_samples : int
        Largest number of samples the path may need (its chord length over
        ``ds``).
    min_leg_m : float
        Smallest distance between consecutive waypoints (m); closer ones are
        a repeat in all but name and make the spline numerically degenerate.
    sampling : str
        ``"arc-length"`` (default: samples ``ds`` apart along the curve) or
        ``"parameter"`` (the authors' ``cubic_spline_planner.calc_spline_course``:
        ``np.arange(0, s[-1], ds)`` in the chord-length parameter, so samples
        lie further apart than ``ds`` where the spline is longer than its
        chords, as in a sharp turn, and the final waypoint is left out).

    Raises
    ------
    InputError
        For waypoints that are not an (n, 2) array of at least two finite
        points, consecutive waypoints closer than ``min_leg_m``, a path
        that doubles back at a waypoint, one that needs more than
        ``max_samples`` samples, or a spline with a cusp or loop: one that
        turns by more than 90 degrees between two consecutive samples.
    """
    pts = np.asarray(waypoints, dtype=float)
    return Path(*_spline_samples(pts, ds, bc_type, max_turn_deg, max_samples, min_leg_m, sampling))


@pure_cache(maxsize=16)
def _spline_samples(
    pts: np.ndarray,
    ds: float,
    bc_type: str,
    max_turn_deg: float,
    max_samples: int,
    min_leg_m: float,
    sampling: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The samples ``x, y, yaw, curvature, s`` of :func:`spline_path` (same parameters, float waypoints).

    A cache of a pure function (:func:`~formation_mpc.world.memo.pure_cache`):
    a sweep builds the same path for every run. Waypoints that fail a check
    raise here every time (nothing is stored for them).
    """
    _check_settings(pts, ds, bc_type)
    chord = _check_legs(pts, min_leg_m, max_turn_deg)
    t = np.concatenate([[0.0], np.cumsum(chord)])
    if t[-1] / ds > max_samples:
        raise InputError(
            f"waypoints: the path is at least {t[-1]:.6g} m long; at path.ds = {ds:g} m that is more "
            f"than {max_samples} samples"
        )
    if pts.shape[0] == 2 and bc_type == "not-a-knot":
        bc_type = "natural"
    from scipy.interpolate import CubicSpline  # here, not at import: scipy.interpolate takes ~0.3 s

    sx = CubicSpline(t, pts[:, 0], bc_type=bc_type)
    sy = CubicSpline(t, pts[:, 1], bc_type=bc_type)
    tt, s = _sample_parameters(sx, sy, t[-1], ds, sampling)
    _check_no_cusp(sx, sy, t, chord, ds, tt, s, bc_type)
    dx, dy = sx(tt, 1), sy(tt, 1)
    ddx, ddy = sx(tt, 2), sy(tt, 2)
    yaw = np.unwrap(np.arctan2(dy, dx))
    curvature = (dx * ddy - dy * ddx) / np.power(dx * dx + dy * dy, 1.5)
    return sx(tt), sy(tt), yaw, curvature, s


def _check_settings(pts: np.ndarray, ds: float, bc_type: str) -> None:
    """Refuse waypoints that are not n >= 2 finite points, a non-positive ``ds``, an unknown ``bc_type``."""
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
        raise InputError(f"waypoints: expected at least 2 points of (x, y), got shape {pts.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
    if bad.size:
        raise InputError(f"waypoints: every coordinate must be a finite number; waypoint {bad[0] + 1} is not")
    if not (np.isfinite(ds) and ds > 0):
        raise InputError(f"path.ds: expected a positive sample spacing (m), got {ds!r}")
    if bc_type not in ("natural", "not-a-knot"):
        raise InputError(f"path.spline_bc: expected natural or not-a-knot, got {bc_type!r}")


def _check_legs(pts: np.ndarray, min_leg_m: float, max_turn_deg: float) -> np.ndarray:
    """The legs' chord lengths (m), after refusing repeated or too close waypoints and doubling back."""
    legs = np.diff(pts, axis=0)
    chord = np.hypot(*legs.T)
    same = np.flatnonzero(chord <= 0)
    if same.size:
        raise InputError(
            f"waypoints: consecutive waypoints must differ; waypoints {same[0] + 1} and {same[0] + 2} "
            f"are both ({pts[same[0], 0]:g}, {pts[same[0], 1]:g})"
        )
    close = np.flatnonzero(chord < min_leg_m)
    if close.size:
        i = close[0]
        raise InputError(
            f"waypoints: waypoints {i + 1} and {i + 2} are only {chord[i]:.3g} m apart "
            f"(at ({pts[i, 0]:g}, {pts[i, 1]:g})); consecutive waypoints must be at least "
            f"{min_leg_m:g} m apart"
        )
    if pts.shape[0] > 2:
        cross = legs[:-1, 0] * legs[1:, 1] - legs[:-1, 1] * legs[1:, 0]
        dot = np.einsum("ij,ij->i", legs[:-1], legs[1:])
        turn = np.degrees(np.abs(np.arctan2(cross, dot)))
        back = np.flatnonzero(turn > max_turn_deg)
        if back.size:
            i = back[0] + 1
            raise InputError(
                f"waypoints: the path doubles back at waypoint {i + 1} ({pts[i, 0]:g}, {pts[i, 1]:g}): "
                f"it turns by {turn[back[0]]:.0f} deg there, more than {max_turn_deg:g} deg"
            )
    return chord


def _sample_parameters(
    sx: Any, sy: Any, t_end: float, ds: float, sampling: str
) -> tuple[np.ndarray, np.ndarray]:
    """The spline parameter ``tt`` and arc length ``s`` (m) of every sample.

    The arc length ``s(t)`` comes from trapezoidal quadrature on a fine grid;
    ``"arc-length"`` samples it every ``ds`` (and at its end), ``"parameter"``
    samples ``t`` every ``ds`` (the final waypoint left out).
    """
    fine = np.linspace(0.0, t_end, max(2001, int(t_end / ds) * 20 + 1))
    speed = np.hypot(sx(fine, 1), sy(fine, 1))
    s_fine = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))])
    length = s_fine[-1]
    if not np.isfinite(length):  # pragma: no cover - guarded by the checks above
        raise InputError("waypoints: the spline through them is numerically degenerate")
    count = int(np.floor(length / ds + 1e-9))
    s = np.arange(count + 1) * ds
    if length - s[-1] > 1e-6 * ds:
        s = np.append(s, length)
    if s.size < 2:
        raise InputError(f"waypoints: the path is only {length:.3g} m long, less than one sample")
    tt = np.interp(s, s_fine, fine)
    if sampling == "parameter":
        tt = np.arange(0.0, t_end, ds)
        s = np.interp(tt, fine, s_fine)
    return tt, s


def _check_no_cusp(
    sx: Any, sy: Any, t: np.ndarray, chord: np.ndarray, ds: float, tt: np.ndarray, s: np.ndarray, bc_type: str
) -> None:
    """Refuse a spline that turns by more than 90 degrees between two consecutive samples (a cusp or a loop).

    The total turning of the tangent is taken on a grid that resolves every
    leg (``t`` the waypoints' parameters, ``chord`` the legs' lengths)
    however short: a cusp (the spline stops and reverses) or a small loop
    turns a lot. ``tt`` and ``s`` are the samples' parameters and arc lengths.
    """
    check = np.unique(np.concatenate([
        np.linspace(t[i], t[i + 1], max(20, int(np.ceil(chord[i] / ds * 20))) + 1) for i in range(chord.size)
    ]))
    heading = np.unwrap(np.arctan2(sy(check, 1), sx(check, 1)))
    turning = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(heading)))])
    per_sample = np.diff(np.interp(tt, check, turning))
    worst = int(np.argmax(per_sample))
    if per_sample[worst] > 0.5 * np.pi:
        raise InputError(
            f"waypoints: the spline turns by {np.degrees(per_sample[worst]):.0f} deg within one sample "
            f"near s = {s[worst]:.2f} m ({float(sx(tt[worst])):.2f}, {float(sy(tt[worst])):.2f}): the "
            f"waypoints make a cusp or a loop there (or path.ds = {ds:g} m is too coarse for the turn)"
            + ("; the natural spline (path.spline_bc) may not hook" if bc_type == "not-a-knot" else "")
        )


def nearest_index(path: Path, point: np.ndarray, start: int, window: int) -> int:
    """Index of the sample nearest ``point`` among ``start .. start + window``.

    The search never looks back, so its cost does not grow with path length.
    """
    stop = min(len(path), start + window + 1)
    dx = path.x[start:stop] - point[0]
    dy = path.y[start:stop] - point[1]
    return start + int(np.argmin(dx * dx + dy * dy))


def distance_to_polyline(path: Path, points: np.ndarray) -> np.ndarray:
    """Distance (m) from each of ``points`` (n, 2) to the path's sample polyline."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    samples = path.points
    if len(samples) == 1:
        return np.hypot(*(pts - samples[0]).T)
    _, idx = _sample_tree(samples.shape, samples.tobytes()).query(pts)
    # the segments before and after the nearest sample (rows 0 and 1), clipped to the polyline
    seg = np.clip(idx + _BEFORE_AFTER, 0, len(samples) - 2)
    a = samples[seg]
    ab = samples[seg + 1] - a
    t = np.clip(np.einsum("kij,kij->ki", pts - a, ab) / np.einsum("kij,kij->ki", ab, ab), 0.0, 1.0)
    gap = pts - (a + t[..., None] * ab)
    d = np.hypot(gap[..., 0], gap[..., 1])
    return np.minimum(np.minimum(np.inf, d[0]), d[1])


_BEFORE_AFTER = np.array([[-1], [0]])
"""Offsets from a sample to the first points of the segments before and after it."""
_BEFORE_AFTER.setflags(write=False)


@functools.lru_cache(maxsize=8)
def _sample_tree(shape: tuple[int, ...], data: bytes) -> Any:
    """A k-d tree (``scipy.spatial.cKDTree``) of the float64 points of ``shape`` stored in ``data``.

    A cache of a pure function of the points (every run's tracking error
    searches its centerline's samples); the tree is only queried, never
    handed out.
    """
    from scipy.spatial import cKDTree

    return cKDTree(np.frombuffer(data, dtype=float).reshape(shape))


def polyline_stray(
    waypoints: np.ndarray, points: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) of each of ``points`` (N, 2) from the polyline through ``waypoints``; its nearest leg.

    Parameters
    ----------
    waypoints : ndarray, shape (n, 2)
        The polyline's vertices (m), consecutive ones distinct.
    points : ndarray, shape (N, 2)
        Points to measure, such as a spline's samples (m).
    spacing : float
        Spacing of the polyline samples that find each point's nearest leg
        (m); the distance itself is exact to that leg and its neighbours.

    Returns
    -------
    distance : ndarray, shape (N,)
        Distance to the polyline (m).
    leg : ndarray, shape (N,)
        Index of the nearest leg (leg ``i`` joins waypoints ``i`` and ``i + 1``).
    """
    pts = np.asarray(waypoints, dtype=float)
    q = np.atleast_2d(np.asarray(points, dtype=float))
    return _stray_tables(pts, q, float(spacing))


@pure_cache(maxsize=8)
def _stray_tables(pts: np.ndarray, q: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`polyline_stray` of float arrays; a cache of a pure function (the path checks of every run)."""
    from scipy.spatial import cKDTree

    legs = np.diff(pts, axis=0)
    chord = np.hypot(*legs.T)
    counts = np.maximum(1, np.ceil(chord / spacing)).astype(int)
    leg_of = np.repeat(np.arange(chord.size), counts)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    frac = (np.arange(leg_of.size) - starts) / counts[leg_of]
    dense = np.vstack([pts[leg_of] + frac[:, None] * legs[leg_of], pts[-1:]])
    _, nearest = cKDTree(dense).query(q)
    leg = np.append(leg_of, chord.size - 1)[nearest]
    best = np.full(len(q), np.inf)
    best_leg = leg.copy()
    for shift in (-1, 0, 1):
        j = np.clip(leg + shift, 0, chord.size - 1)
        a, ab = pts[j], legs[j]
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
        d = np.hypot(*(q - a - t[:, None] * ab).T)
        better = d < best
        best = np.where(better, d, best)
        best_leg = np.where(better, j, best_leg)
    return best, best_leg


def sharp_turns(path: Path, radius_m: float) -> list[tuple[int, int, float]]:
    """Stretches of ``path`` that bend one way tighter than ``radius_m``: ``(first, last, turn_rad)``.

    ``first`` and ``last`` are sample indices; ``turn_rad`` is the heading
    change over the stretch (the integral of the curvature, rad, signed).
    """
    if radius_m <= 0:
        return []
    kappa = path.curvature
    sign = np.where(kappa > 1.0 / radius_m, 1, np.where(kappa < -1.0 / radius_m, -1, 0))
    # maximal runs of one nonzero sign: [start, stop) between the places where the sign changes
    edges = np.concatenate([[0], np.flatnonzero(np.diff(sign)) + 1, [len(sign)]])
    out = []
    for start, stop in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
        if sign[start] == 0:
            continue
        ds = np.diff(path.s[start : stop + 1]) if stop < len(sign) else np.diff(path.s[start:stop])
        out.append((start, stop - 1, float(np.sum(kappa[start : start + ds.size] * ds))))
    return out
