"""Curvature speed profile (paper eq. 19) with a floor and an end taper."""

from __future__ import annotations

import numpy as np

from formation_mpc.settings.schema import SpeedSettings
from formation_mpc.world.memo import pure_cache


def speed_profile(
    curvature: np.ndarray, settings: SpeedSettings, arc_length: np.ndarray | None = None
) -> np.ndarray:
    """Target speed at each path sample (m/s).

    ``v = min(cruise, k_curv / (|kappa| + epsilon))``, floored at
    ``min_speed``, then multiplied over the last ``taper_samples`` samples by
    a cosine ramp that reaches 0 at the final sample. When ``arc_length``
    is given and ``settings.max_decel > 0``, the profile is then lowered so
    that no target needs harder braking than ``max_decel``
    (:func:`braking_limited`): eq. 19 drops from cruise to a few tenths of
    a metre per second within centimetres at a sharp corner or the end.

    Parameters
    ----------
    curvature : ndarray, shape (N,)
        Signed curvature of the robot's own path (1/m).
    settings : SpeedSettings
        Cruise speed, ``k_curv``, ``epsilon``, floor, taper length, braking limit.
    arc_length : ndarray, shape (N,), optional
        Arc length of the samples (m), needed for the braking limit.
    """
    kappa = np.abs(np.asarray(curvature, dtype=float))
    with np.errstate(divide="ignore"):
        v = np.minimum(settings.cruise, settings.k_curv / (kappa + settings.epsilon))
    v = np.maximum(v, settings.min_speed)
    n = min(settings.taper_samples, v.size - 1)
    if n > 0:
        # factor 1 at n samples before the end, 0 at the end
        remaining = np.arange(n, -1, -1) / n
        v[-(n + 1) :] *= 0.5 * (1.0 - np.cos(np.pi * remaining))
    else:
        v[-1] = 0.0
    if arc_length is not None and settings.max_decel > 0:
        v = braking_limited(v, arc_length, settings.max_decel)
    return v


def braking_limited(v: np.ndarray, arc_length: np.ndarray, decel: float) -> np.ndarray:
    """``v`` lowered so that braking at ``decel`` (m/s^2) reaches every later target.

    A backward pass: ``v_i <= sqrt(v_{i+1}^2 + 2 decel (s_{i+1} - s_i))``.
    """
    return _braking_limited(np.asarray(v, dtype=float), np.asarray(arc_length, dtype=float), float(decel))


@pure_cache(maxsize=128)
def _braking_limited(v: np.ndarray, arc_length: np.ndarray, decel: float) -> np.ndarray:
    """:func:`braking_limited` of float arrays; a cache of a pure function (every robot of every run)."""
    out = v.copy()
    ds = np.diff(arc_length)
    for i in range(out.size - 2, -1, -1):
        out[i] = min(out[i], np.sqrt(out[i + 1] ** 2 + 2.0 * decel * ds[i]))
    return out


def stop_cap(arc_length: np.ndarray, decel: float, v_max: float) -> np.ndarray:
    """Highest speed (m/s) from which braking at ``decel`` stops at the path end."""
    s = np.asarray(arc_length, dtype=float)
    if decel <= 0:
        return np.full(s.size, float(v_max))
    return np.minimum(np.sqrt(2.0 * decel * (s[-1] - s)), v_max)


def scripts_speed_profile(
    center_curvature: np.ndarray, offset_norm: float, settings: SpeedSettings
) -> np.ndarray:
    """The authors' scripts' profile of one robot (``speed.profile = "scripts"``) (m/s).

    Both scripts' ``run_formation_simulation`` feed eq. 19 with the
    centerline's signed curvature turned into ``k / (1 - k |offset|)``
    (unchanged where ``|1 - k |offset|| <= 1e-3``), ``|offset|`` being the
    robot's distance from the formation centre, so the four robots of the
    square share one profile. ``calc_speed_profile`` then uses ``cruise``
    where ``|k| < epsilon``, floors at ``min_speed``, and multiplies sample
    ``-i`` (``i = 1 .. N``) by ``0.5 (1 + cos(pi i / N))``: 0 at ``N`` samples
    before the end, 0.98 at the last sample.

    Parameters
    ----------
    center_curvature : ndarray, shape (N,)
        Signed centerline curvature at the robot's samples (1/m).
    offset_norm : float
        The robot's distance from the formation centre (m).
    settings : SpeedSettings
        Cruise speed, ``k_curv``, ``epsilon``, floor, taper length.
    """
    k = np.asarray(center_curvature, dtype=float)
    scale = 1.0 - k * offset_norm
    with np.errstate(divide="ignore", invalid="ignore"):
        ck = np.where(np.abs(scale) > 1e-3, k / scale, k)
        v = np.where(
            np.abs(ck) < settings.epsilon,
            settings.cruise,
            np.minimum(settings.cruise, settings.k_curv / (np.abs(ck) + settings.epsilon)),
        )
    v = np.maximum(v, settings.min_speed)
    n = min(settings.taper_samples, v.size)
    if n > 0:
        i = np.arange(1, n + 1)
        v[-i] *= 0.5 * (1.0 + np.cos(np.pi * i / n))
    return v
