"""Strategy weights and graphs (world/strategies.py) against the paper's Table I and section V."""

from __future__ import annotations

import pytest

from formation_mpc.errors import InputError
from formation_mpc.settings.schema import paper_config, resolve_settings
from formation_mpc.world.formation import square_formation
from formation_mpc.world.strategies import make_strategy

SQUARE = square_formation(0.5)


def test_table_i_weights_single_and_dual() -> None:
    """Table I: Q, R, Rd, Qf = Q; w_x, w_y, w_theta; lateral 300; velocity 5; T 5, dt 0.05 s."""
    single, dual = paper_config("single"), paper_config("dual")
    assert single.weights.q == (500.0, 500.0, 20.0, 1.0)
    assert dual.weights.q == (1000.0, 1000.0, 20.0, 1.0)
    for s, (wx, wy, wt) in ((single, (1000.0, 3000.0, 500.0)), (dual, (8000.0, 3000.0, 1000.0))):
        assert s.weights.qf == s.weights.q
        assert s.weights.r == (0.1, 0.1)
        assert s.weights.rd == (0.5, 1.0)
        assert (s.weights.formation_x, s.weights.formation_y, s.weights.formation_theta) == (wx, wy, wt)
        assert s.weights.lateral == 300.0
        assert s.weights.velocity == 5.0
        assert (s.mpc.horizon, s.mpc.dt) == (5, 0.05)
        assert (s.limits.v_max, s.limits.a_max, s.limits.domega_max) == (5.0, 5.0, 5.0)
        assert s.limits.omega_max == pytest.approx(2.0944, abs=1e-4)


def test_single_leader_graph_eq16() -> None:
    """Eq. 16: robots 1-3 couple to robot 0 with (w_x, w_y, w_theta) = (1000, 3000, 500)."""
    graph = make_strategy(paper_config("single"), SQUARE)
    assert graph.name == "single"
    assert [(c.robot, c.other, c.w_x, c.w_y, c.w_theta) for c in graph.couplings] == [
        (1, 0, 1000.0, 3000.0, 500.0), (2, 0, 1000.0, 3000.0, 500.0), (3, 0, 1000.0, 3000.0, 500.0),
    ]
    assert graph.couplings_of(0) == ()
    assert graph.solve_order[0] == 0
    assert graph.unlock_leader == {2: 0, 3: 0}  # the rear row only
    assert graph.boost_leader == {1: 0, 2: 0, 3: 0}


@pytest.mark.parametrize(("peer", "peer_x"), [("paper", 0.0), ("full", 3000.0)])
def test_dual_leader_graph_eqs17_18(peer: str, peer_x: float) -> None:
    """Eq. 17: 2 follows 0, 3 follows 1 with (8000, 3000), no heading term; eq. 18: 0 and 1 hold
    their lateral separation with w_y (and, in the full mode, the along-track one with w_y too)."""
    settings = resolve_settings("dual", None, [f'strategy.peer_coupling="{peer}"'])
    graph = make_strategy(settings, SQUARE)
    got = {(c.robot, c.other): (c.w_x, c.w_y, c.w_theta) for c in graph.couplings}
    assert got == {
        (0, 1): (peer_x, 3000.0, 0.0), (1, 0): (peer_x, 3000.0, 0.0),
        (2, 0): (8000.0, 3000.0, 0.0), (3, 1): (8000.0, 3000.0, 0.0),
    }
    assert graph.unlock_leader == {2: 0, 3: 1} == graph.boost_leader
    order = graph.solve_order
    assert {order[0], order[1]} == {0, 1}


def test_hybrid_starts_on_the_dual_graph_and_unknown_names_are_refused() -> None:
    graph = make_strategy(resolve_settings("hybrid", None, None), SQUARE)
    assert graph.name == "hybrid"
    assert {(c.robot, c.other) for c in graph.couplings} == {(0, 1), (1, 0), (2, 0), (3, 1)}
    settings = paper_config("single")
    bad = settings.__class__(**{**settings.__dict__, "strategy": settings.strategy.__class__(name="ring")})
    with pytest.raises(InputError, match="strategy.name"):
        make_strategy(bad, SQUARE)


def test_coupling_scaled_multiplies_every_weight() -> None:
    c = make_strategy(paper_config("single"), SQUARE).couplings[0].scaled(0.25)
    assert (c.w_x, c.w_y, c.w_theta) == (250.0, 750.0, 125.0)


def test_dual_graph_couples_every_front_row_neighbour_and_is_named_dual() -> None:
    from formation_mpc.world.formation import grid_formation
    from formation_mpc.world.strategies import dual_leader

    graph = dual_leader(paper_config("dual"), grid_formation(2, 3, 0.5))
    assert graph.name == "dual"
    pairs = {(c.robot, c.other) for c in graph.couplings}
    assert pairs == {(0, 1), (1, 0), (1, 2), (2, 1), (3, 0), (4, 1), (5, 2)}


def test_the_memoized_layout_is_the_formation_s_own_rows_and_columns() -> None:
    import numpy as np

    from formation_mpc.world.formation import make_formation, offsets_formation
    from formation_mpc.world.strategies import _layout

    rng = np.random.default_rng(4)
    formations = [make_formation(shape, 0.5) for shape in ("square", "grid:3x2:0.6", "grid:1x4:0.5",
                                                           "grid:5x1:0.5", "grid:4x5:0.7")]
    formations += [offsets_formation(np.round(rng.normal(0.0, 1.0, (7, 2)), 1)) for _ in range(5)]
    for formation in formations:
        front, ahead, order = _layout(formation.offsets)
        assert front == formation.front_row()
        assert ahead == tuple(-1 if (j := formation.ahead_in_column(i)) is None else j
                              for i in range(formation.size))
        assert order == tuple(sorted(range(formation.size), key=lambda i: (-formation.offsets[i, 0], i)))
