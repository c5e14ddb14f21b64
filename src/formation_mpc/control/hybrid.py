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

from formation_mpc.core.jit import njit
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


MODE_STATE = ("mode", "blend", "since_switch_s", "switches")
"""The entries of :func:`step_mode`'s ``state``: mode (0 dual, 1 single), blend, s, count."""
MODE_PARAMS = ("hybrid_enter_curvature", "hybrid_exit_curvature", "hybrid_min_dwell_s", "hybrid_blend_s")
"""The entries of :func:`step_mode`'s ``params``: those ``[strategy]`` fields (1/m, 1/m, s, s)."""


@njit
def curvature_ahead(curvature: np.ndarray, index: int, lookahead_samples: int) -> float:
    """Largest ``|kappa|`` (1/m) of the centerline from sample ``index`` over the look-ahead (0 past it)."""
    stop = min(curvature.size, index + lookahead_samples + 1)
    largest = 0.0
    for j in range(max(index, 0), stop):
        largest = max(largest, abs(curvature[j]))
    return largest


@njit
def step_mode(state: np.ndarray, kappa_ahead: float, params: np.ndarray, dt: float) -> None:
    """Advance the hybrid ``state`` (4,) (:data:`MODE_STATE`) one step of ``dt`` seconds, in place.

    Given the curvature ahead (1/m) and ``params`` (:data:`MODE_PARAMS`): after
    the dwell time a switch to single leader above the enter threshold, back to
    dual below the exit threshold (hysteresis), and the blend moving toward its
    mode by at most ``dt / hybrid_blend_s`` (at once when that is 0), within [0, 1].
    """
    mode, blend, switches = state[0], state[1], state[3]
    since = state[2] + dt
    enter, leave, dwell, blend_s = params[0], params[1], params[2], params[3]
    if since >= dwell:
        if mode == 0.0 and kappa_ahead > enter:
            mode, since, switches = 1.0, 0.0, switches + 1.0
        elif mode == 1.0 and kappa_ahead < leave:
            mode, since, switches = 0.0, 0.0, switches + 1.0
    target = 1.0 if mode == 1.0 else 0.0
    rate = dt / blend_s if blend_s > 0 else 1.0
    move = min(max(target - blend, -rate), rate)
    state[0], state[1], state[2], state[3] = mode, min(max(blend + move, 0.0), 1.0), since, switches


def mode_params(settings: StrategySettings) -> np.ndarray:
    """``params`` (4,) of :func:`step_mode` from the ``[strategy]`` settings."""
    return np.array([float(getattr(settings, name)) for name in MODE_PARAMS])


def as_array(state: HybridState) -> np.ndarray:
    """``state`` as :func:`step_mode`'s array (:data:`MODE_STATE`)."""
    return np.array([float(state.mode == SINGLE), state.blend, state.since_switch_s, float(state.switches)])


def from_array(values: np.ndarray) -> HybridState:
    """The :class:`HybridState` of :func:`step_mode`'s array."""
    return HybridState(mode=SINGLE if values[0] == 1.0 else DUAL, blend=float(values[1]),
                       since_switch_s=float(values[2]), switches=int(values[3]))


def update(state: HybridState, kappa_ahead: float, settings: StrategySettings, dt: float) -> HybridState:
    """The state after one step of ``dt`` seconds, given the curvature ahead (1/m) (:func:`step_mode`)."""
    values = as_array(state)
    step_mode(values, float(kappa_ahead), mode_params(settings), float(dt))
    return from_array(values)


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
