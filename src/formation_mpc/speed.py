"""Curvature speed profile (paper eq. 19) with a floor and an end taper."""

from __future__ import annotations

import numpy as np

from formation_mpc.config import SpeedSettings


def speed_profile(curvature: np.ndarray, settings: SpeedSettings) -> np.ndarray:
    """Target speed at each path sample (m/s).

    ``v = min(cruise, k_curv / (|kappa| + epsilon))``, floored at
    ``min_speed``, then multiplied over the last ``taper_samples`` samples by
    a cosine ramp that reaches 0 at the final sample.

    Parameters
    ----------
    curvature : ndarray, shape (N,)
        Signed curvature of the robot's own path (1/m).
    settings : SpeedSettings
        Cruise speed, ``k_curv``, ``epsilon``, floor and taper length.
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
    return v
