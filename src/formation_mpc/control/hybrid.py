"""Hybrid coordination: dual leader on straight stretches, single leader through sharp turns.

The paper proposes this switch as future work. Here the mode follows the
largest centerline curvature the formation will meet within a look-ahead
distance, with hysteresis (a higher threshold to enter single-leader mode
than to leave it) and a minimum dwell time, so it does not chatter. A switch
blends the two graphs' formation weights over a transition time, so the
controls do not jump.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_mpc.settings.schema import StrategySettings
from formation_mpc.world.strategies import Coupling, LeaderGraph

DUAL, SINGLE = "dual", "single"


@dataclass
class HybridState:
    """Mode and blend of a hybrid run.

    Attributes
    ----------
    mode : str
        ``"dual"`` or ``"single"``: the graph being switched to.
    blend : float
        Weight of the single-leader graph, 0 (dual) to 1 (single).
    since_switch_s : float
        Time since the last switch (s).
    switches : int
        Number of mode switches so far.
    """

    mode: str = DUAL
    blend: float = 0.0
    since_switch_s: float = float("inf")
    switches: int = 0


def curvature_ahead(curvature: np.ndarray, index: int, lookahead_samples: int) -> float:
    """Largest ``|kappa|`` (1/m) of the centerline from sample ``index`` over the look-ahead."""
    stop = min(curvature.size, index + lookahead_samples + 1)
    return float(np.max(np.abs(curvature[index:stop]))) if stop > index else 0.0


def update(state: HybridState, kappa_ahead: float, settings: StrategySettings, dt: float) -> HybridState:
    """The state after one step of ``dt`` seconds, given the curvature ahead (1/m)."""
    mode = state.mode
    since = state.since_switch_s + dt
    switches = state.switches
    if since >= settings.hybrid_min_dwell_s:
        if mode == DUAL and kappa_ahead > settings.hybrid_enter_curvature:
            mode, since, switches = SINGLE, 0.0, switches + 1
        elif mode == SINGLE and kappa_ahead < settings.hybrid_exit_curvature:
            mode, since, switches = DUAL, 0.0, switches + 1
    target = 1.0 if mode == SINGLE else 0.0
    rate = dt / settings.hybrid_blend_s if settings.hybrid_blend_s > 0 else 1.0
    blend = float(np.clip(state.blend + np.clip(target - state.blend, -rate, rate), 0.0, 1.0))
    return HybridState(mode=mode, blend=blend, since_switch_s=since, switches=switches)


def blended_couplings(
    dual: LeaderGraph, single: LeaderGraph, blend: float, robot: int
) -> tuple[Coupling, ...]:
    """``robot``'s couplings: the dual graph's scaled by ``1 - blend``, the single graph's by ``blend``."""
    parts = []
    if blend < 1.0:
        parts += [c.scaled(1.0 - blend) for c in dual.couplings_of(robot)]
    if blend > 0.0:
        parts += [c.scaled(blend) for c in single.couplings_of(robot)]
    return tuple(parts)
