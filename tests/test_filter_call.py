"""The filter's compiled call against the same steps taken one by one, bit for bit.

:func:`~formation_mpc.sim.safety_filter.filter_call` does in one compiled
call what :meth:`SafetyFilter.apply` used to do between compiled pieces: the
safe-step test, the call's pairs and floors, the doomed rows, the QP; and
the braking blend is compiled too. The reference here is that sequence of
pieces with the blend in numpy; every return must be the same, exactly, on
crowded random teams (doomed rows and braking blends included: with one QP
iteration the blend runs often).
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.sim import safety_filter as sf
from test_safety_neighbours import make_filter, random_dense_team


def apply_by_pieces(f: sf.SafetyFilter, x: np.ndarray, u_nom: np.ndarray, u_prev: np.ndarray) -> tuple:
    """``SafetyFilter.apply`` as a sequence of the module's compiled pieces (the filter as it was)."""
    h = sf.safe_margin(x, u_nom, u_prev, f.geo, f.fixed_pairs)
    if h >= 0.0:
        return u_nom, float(h), False
    pairs = sf.step_pairs(x, u_nom, u_prev, f.geo, f.fixed_pairs)
    _rows, floor = sf.next_rows(x, u_nom, u_prev, f.geo, pairs, sf.ACTIVE_M)
    doomed = floor < -max(f.fault_slack, 1e-3)
    if np.any(doomed):
        robots = sf._row_members(pairs, np.flatnonzero(doomed)).ravel()
        robots = np.unique(robots[robots >= 0])
        u_brake = sf.braking_inputs(x, u_prev, f.a_max, f.domega_step, f.dt)
        u_nom = u_nom.copy()
        u_nom[robots] = u_brake[robots]
        floor = np.where(doomed, -np.inf, floor)
        h = f._lowest(x, u_nom, u_prev, pairs, floor)
        if h >= 0.0:
            return u_nom, h, True
    u, h, solved = sf.sqp(x, u_nom, u_prev, f.geo, pairs, floor, f._raw, f.sqp_iterations)
    if solved:
        return u, float(h), bool(np.any(doomed))
    u, h, infeasible = blend_readable(f, x, u_nom, u_prev, pairs, floor)
    return u, h, infeasible or bool(np.any(doomed))


def blend_readable(f: sf.SafetyFilter, x, u_nom, u_prev, pairs, floor) -> tuple:  # noqa: ANN001
    """The braking blend in numpy, as the filter had it before it was compiled."""
    n = x.shape[0]
    u_brake = sf.braking_inputs(x, u_prev, f.a_max, f.domega_step, f.dt)
    members = np.zeros(n, dtype=bool)
    h = sf.next_rows(x, u_nom, u_prev, f.geo, pairs, sf.ACTIVE_M)[0] - floor
    best_u, best_h = u_nom, float(np.min(h))
    while True:
        grow = sf._row_members(pairs, np.array([int(np.argmin(h))]))[0]
        grow = grow[grow >= 0]
        if members[grow].all():
            if members.all():
                break
            members[:] = True
        members[grow] = True
        u = np.where(members[:, None], u_brake, u_nom)
        h = sf.next_rows(x, u, u_prev, f.geo, pairs, sf.ACTIVE_M)[0] - floor
        if np.min(h) > best_h:
            best_u, best_h = u, float(np.min(h))
        if best_h >= 0.0:
            break
    if best_h < 0.0:
        return best_u, best_h, True
    lo, hi = 0.0, 1.0
    for _ in range(f.bisections):
        mid = 0.5 * (lo + hi)
        u = np.where(members[:, None], u_brake + mid * (u_nom - u_brake), u_nom)
        h_mid = float(np.min(sf.next_rows(x, u, u_prev, f.geo, pairs, sf.ACTIVE_M)[0] - floor))
        if h_mid >= 0.0:
            lo, best_h = mid, h_mid
        else:
            hi = mid
    return np.where(members[:, None], u_brake + lo * (u_nom - u_brake), u_nom), best_h, False


@pytest.mark.parametrize("n, spacing", [(3, 0.35), (5, 0.5), (9, 0.8), (60, 0.5)])
@pytest.mark.parametrize("iterations", [1, 3])
def test_the_compiled_call_returns_what_the_pieces_return(n: int, spacing: float, iterations: int) -> None:
    rng = np.random.default_rng(7 * n + iterations)
    f = make_filter(n)
    object.__setattr__(f, "sqp_iterations", iterations)
    seen = {"passed": 0, "doomed": 0, "changed": 0, "blends": 0}
    for _ in range(60 if n < 60 else 8):
        x, u, u_prev = random_dense_team(rng, n, spacing)
        done = sf.filter_call(x, u, u_prev, f.geo, f.fixed_pairs, f._raw, iterations, np.empty(0))[3]
        seen["blends"] += not done  # apply goes on to the braking blend
        got = f.apply(x, u, u_prev)
        want = apply_by_pieces(f, x, u, u_prev)
        assert np.array_equal(got[0], want[0])
        assert got[1] == want[1] or (np.isnan(got[1]) and np.isnan(want[1]))
        assert got[2] == want[2]
        seen["passed"] += np.array_equal(got[0], u)
        seen["doomed"] += got[2]
        seen["changed"] += not np.array_equal(got[0], u)
    assert seen["changed"] > 0 and (n >= 60 or seen["doomed"] > 0)
    assert iterations > 1 or n >= 60 or seen["blends"] > 0  # the compiled blend was compared too
