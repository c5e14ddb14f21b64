"""Whether a run fits in memory: the log's and the metrics' bytes, checked before the run starts."""

from __future__ import annotations

import math

from formation_mpc.errors import InputError
from formation_mpc.settings.schema import Settings
from formation_mpc.sim.pair_chunks import PAIR_STEP_BYTES, chunk_bytes

MAX_RUN_BYTES = 4_000_000_000
"""Largest memory a run's log and metrics may need (bytes); a larger run is refused before it starts."""


def run_bytes(steps: int, robots: int, horizon: int) -> int:
    """Memory a run of ``steps`` control steps needs for its log and its metrics (bytes), an upper bound.

    The log keeps per step and robot the predicted horizon (``4 (T + 1)``
    numbers) and about 16 more. The metrics over the side pairs (at most 3
    per robot) hold a few arrays of them over the whole run; those over every
    pair go over the ``steps + 1`` recorded states a chunk at a time and need
    one chunk and the pair tables
    (:func:`formation_mpc.sim.pair_chunks.chunk_bytes`).
    """
    pairs = robots * (robots - 1) // 2
    log = 8 * steps * robots * (4 * (horizon + 1) + 16)
    sides = PAIR_STEP_BYTES * 3 * robots * (steps + 1)
    return log + sides + chunk_bytes(steps + 1, pairs)


def check_run_budget(settings: Settings, robots: int, duration_s: float | None = None) -> int:
    """The number of control steps a run may take, after checking it fits in memory.

    Parameters
    ----------
    settings : Settings
        Resolved configuration (``mpc.dt``, ``mpc.horizon``, ``goal.max_time_s``).
    robots : int
        Team size.
    duration_s : float, optional
        Cap on simulated time (s).

    Raises
    ------
    InputError
        For a duration shorter than one control step (nothing would be
        simulated), or a run whose log and metrics would need more than
        ``MAX_RUN_BYTES``.
    """
    dt = settings.mpc.dt
    limit = settings.goal.max_time_s if duration_s is None else min(duration_s, settings.goal.max_time_s)
    steps = int(math.floor(limit / dt + 1e-9))
    if steps < 1:
        capped = duration_s is not None and duration_s < settings.goal.max_time_s
        what = "duration" if capped else "goal.max_time_s"
        raise InputError(
            f"{what}: {limit:g} s is shorter than one control step (mpc.dt = {dt:g} s): nothing would be "
            "simulated"
        )
    need = run_bytes(steps, robots, settings.mpc.horizon)
    if need > MAX_RUN_BYTES:
        raise InputError(
            f"goal.max_time_s: a run of up to {steps} steps ({limit:g} s at mpc.dt = {dt:g} s) with {robots} "
            f"robots and mpc.horizon = {settings.mpc.horizon} would need about {need / 1e9:.3g} GB for its "
            f"log and metrics, more than {MAX_RUN_BYTES / 1e9:g} GB: shorten goal.max_time_s (or the "
            "duration), lower mpc.horizon or use fewer robots"
        )
    return steps
