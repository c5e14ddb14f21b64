"""Contacts and clearances of a recorded run, from its states alone.

Definitions (m): the *clearance* of a pair is the distance between the two
bodies' surfaces, ``||p_i - p_j|| - r_i - r_j``; a pair is in *contact* at a
recorded state when its clearance is negative (the footprints overlap).
Every recorded state counts, the start and the final state included.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from formation_mpc.sim.pair_chunks import CHUNK_BYTES, all_pair_index, distances, step_chunks


def clearances(positions: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
    """Surface-to-surface clearance of every pair at every time.

    Parameters
    ----------
    positions : ndarray, shape (S, n, 2)
        Robot centres (m).
    radii : ndarray, shape (n,)
        Body radii (m).

    Returns
    -------
    clearance : ndarray, shape (S, n (n - 1) / 2)
    pairs : tuple of (int, int)
        The pair of each column.
    """
    n = positions.shape[1]
    pairs = tuple(combinations(range(n), 2))
    i = np.array([p[0] for p in pairs], dtype=int)
    j = np.array([p[1] for p in pairs], dtype=int)
    dist = np.linalg.norm(positions[:, i, :] - positions[:, j, :], axis=-1)
    return dist - (radii[i] + radii[j])[None, :], pairs


def contact_summary(
    states: np.ndarray, radii: np.ndarray, t: np.ndarray, budget_bytes: int = CHUNK_BYTES
) -> dict[str, object]:
    """``min_clearance_m``, ``contact_steps`` and the first contact of a run.

    The states are taken a chunk of times at a time
    (:mod:`formation_mpc.sim.pair_chunks`, ``budget_bytes`` per chunk); the
    values are those of :func:`clearances` over the whole run, bit for bit.

    Parameters
    ----------
    states : ndarray, shape (S, n, 4)
        Recorded states ``[x, y, theta, v]``.
    radii : ndarray, shape (n,)
        Body radii (m).
    t : ndarray, shape (S,)
        Time of each state (s).
    budget_bytes : int
        Memory budget of one chunk (bytes).

    Returns
    -------
    dict
        ``min_clearance_m`` (m), ``contact_steps`` (recorded states with any
        overlap), ``first_contact``: None, or a text naming the pair, the
        time, the overlap and the two speeds, and ``first_contact_step``: the
        index of that state, or None.
    """
    first_robot, second_robot = all_pair_index(states.shape[1])
    touch = (radii[first_robot] + radii[second_robot])[None, :]
    lows, steps, first, first_step = [], 0, None, None
    for rows in step_chunks(states.shape[0], first_robot.size, budget_bytes):
        clear = distances(states[rows, :, :2], first_robot, second_robot) - touch
        touching = np.any(clear < 0.0, axis=1)
        lows.append(np.min(clear))
        steps += int(np.sum(touching))
        if first is None and np.any(touching):
            k = int(np.argmax(touching))
            p = int(np.argmin(clear[k]))
            first_step = rows.start + k
            pair = (int(first_robot[p]), int(second_robot[p]))
            first = contact_text(pair, float(t[first_step]), float(-clear[k, p]), states[first_step])
    return {
        "min_clearance_m": float(np.min(lows)),
        "contact_steps": steps,
        "first_contact": first,
        "first_contact_step": first_step,
    }


def contact_text(pair: tuple[int, int], t: float, overlap_m: float, state: np.ndarray) -> str:
    """``"robots i-j touch at t = ... s (overlap ... m; speeds ... and ... m/s)"``."""
    i, j = pair
    return (
        f"robots {i}-{j} touch at t = {t:.2f} s (overlap {overlap_m:.3f} m; "
        f"speeds {state[i, 3]:.2f} and {state[j, 3]:.2f} m/s)"
    )
