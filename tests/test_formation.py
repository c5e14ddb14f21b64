"""Formations of any size and the leader graphs built on them."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc import simulate
from formation_mpc.errors import InputError
from formation_mpc.settings.schema import paper_config
from formation_mpc.world.formation import (
    grid_formation,
    make_formation,
    path_to_global,
    relax_offset,
    square_formation,
)
from formation_mpc.world.strategies import dual_leader, single_leader


def test_grid_2x2_is_the_paper_square() -> None:
    square = square_formation(0.5)
    grid = make_formation("grid:2x2:0.5")
    np.testing.assert_allclose(grid.offsets, square.offsets)
    assert set(grid.side_pairs) == set(square.side_pairs)


def test_grid_numbering_front_left_row_by_row() -> None:
    f = grid_formation(3, 2, 0.5)
    # robot 0 front-left, 1 front-right, 4 rear-left
    assert f.offsets[0, 0] > f.offsets[2, 0] > f.offsets[4, 0]
    assert f.offsets[0, 1] > 0 > f.offsets[1, 1]
    np.testing.assert_allclose(f.offsets.mean(axis=0), 0.0, atol=1e-12)
    # neighbours: 3 row pairs + 4 column pairs
    assert sorted(f.side_pairs) == sorted([(0, 1), (2, 3), (4, 5), (0, 2), (2, 4), (1, 3), (3, 5)])
    assert f.front_row() == (0, 1)
    assert f.ahead_in_column(4) == 2 and f.ahead_in_column(3) == 1 and f.ahead_in_column(0) is None


def test_formation_file(tmp_path) -> None:
    file = tmp_path / "tri.toml"
    file.write_text("offsets = [[0.5, 0.0], [0.0, 0.4], [0.0, -0.4]]\n")
    f = make_formation(str(file))
    assert f.size == 3
    # nominal distances: 0-1 and 0-2 are 0.640 m, 1-2 is 0.8 m: all below 1.5 x 0.640
    assert set(f.side_pairs) == {(0, 1), (0, 2), (1, 2)}
    np.testing.assert_allclose(f.offsets.mean(axis=0), 0.0, atol=1e-12)


@pytest.mark.parametrize(
    "text, words",
    [
        ("offsets = [[0.0, 0.0]]\n", "at least 2"),
        ("offsets = [[0.0, 0.0], [0.0, 0.01]]\n", "closer than"),
        ("offset = [[0.0, 0.0], [1.0, 0.0]]\n", "unknown key"),
        ("offsets = [[0.0, 'a'], [1.0, 0.0]]\n", "number pairs"),
    ],
)
def test_bad_formation_files(tmp_path, text: str, words: str) -> None:
    file = tmp_path / "bad.toml"
    file.write_text(text)
    with pytest.raises(InputError, match=words):
        make_formation(str(file))


@pytest.mark.parametrize("shape", ["grid:0x3:0.5", "grid:3:0.5", "grid:1x1:0.5", "grid:2x2:-1", "hexagon"])
def test_bad_formation_names(shape: str) -> None:
    with pytest.raises(InputError):
        make_formation(shape)


def test_dual_graph_on_a_grid_follows_columns() -> None:
    f = grid_formation(3, 2, 0.5)
    graph = dual_leader(paper_config("dual"), f)
    pairs = {(c.robot, c.other) for c in graph.couplings}
    assert pairs == {(0, 1), (1, 0), (2, 0), (3, 1), (4, 2), (5, 3)}
    assert graph.unlock_leader == {2: 0, 3: 1, 4: 2, 5: 3}
    # leaders are solved before their followers
    order = graph.solve_order
    for robot, leader in graph.unlock_leader.items():
        assert order.index(leader) < order.index(robot)


def test_single_graph_on_a_grid_couples_everyone_to_robot_0() -> None:
    f = grid_formation(3, 2, 0.5)
    graph = single_leader(paper_config("single"), f)
    assert {c.robot for c in graph.couplings} == {1, 2, 3, 4, 5}
    assert {c.other for c in graph.couplings} == {0}
    assert set(graph.unlock_leader) == {2, 3, 4, 5}


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_square_and_grid_2x2_give_the_same_run(strategy: str) -> None:
    a = simulate(strategy=strategy, path="curved", duration_s=3.0)
    b = simulate(
        strategy=strategy, path="curved", duration_s=3.0, overrides=['formation.shape="grid:2x2:0.5"']
    )
    np.testing.assert_array_equal(a.log.states, b.log.states)


def test_six_robots_run_and_keep_their_spacing_on_a_straight() -> None:
    r = simulate(strategy="dual", path="straight", overrides=['formation.shape="grid:3x2:0.5"'])
    assert r.metrics["robots"] == 6
    assert r.metrics["outcome"] == "goal"
    assert r.metrics["min_pair_distance_m"] > 0.45


def test_unlock_gap_depends_on_the_pair_not_on_the_last_graph() -> None:
    from formation_mpc.settings.schema import resolve_settings
    from formation_mpc.sim.simulation import Simulation
    from formation_mpc.world.scenarios import build_scenario

    sim = Simulation(
        build_scenario(resolve_settings("hybrid", None, ['formation.shape="grid:3x2:0.5"']), "straight")
    )
    # rear-left robot 4: one row behind robot 2 (the dual graph), two rows behind robot 0 (single)
    assert sim.unlock_gap(4, 2) == pytest.approx(0.4)
    assert sim.unlock_gap(4, 0) == pytest.approx(0.9)
    assert sim.unlock_gap(2, 0) == pytest.approx(0.4)


# ----------------------------------------------------------------- eqs. 20-21 and the path frame


def test_relax_offset_eqs20_21_hand_computed() -> None:
    """dx' = dx (1 + kappa sx), dy' = dy (1 + kappa sy) with the signed curvature (left turn > 0)."""
    offset = np.array([0.5, -0.4])
    kappa = np.array([0.0, 1.0, -1.0, 2.0])
    relaxed = relax_offset(offset, kappa, sx=0.3, sy=0.5)
    expected = [
        [0.5, -0.4],  # straight: unchanged
        [0.5 * 1.3, -0.4 * 1.5],  # left turn stretches both components
        [0.5 * 0.7, -0.4 * 0.5],  # right turn shrinks them
        [0.5 * 1.6, -0.4 * 2.0],
    ]
    np.testing.assert_allclose(relaxed, expected, rtol=1e-12)
    # sx and sy act on their own component only
    np.testing.assert_allclose(relax_offset(offset, np.array([1.0]), 0.0, 0.5), [[0.5, -0.6]])
    np.testing.assert_allclose(relax_offset(offset, np.array([1.0]), 0.3, 0.0), [[0.65, -0.4]])


@pytest.mark.parametrize("yaw", [0.0, np.pi / 2, np.pi, -np.pi / 2, 0.6])
def test_path_to_global_rotates_along_onto_the_tangent_and_lateral_onto_the_left_normal(yaw: float) -> None:
    tangent = np.array([np.cos(yaw), np.sin(yaw)])
    normal = np.array([-np.sin(yaw), np.cos(yaw)])
    out = path_to_global(np.array([[1.0, 0.0], [0.0, 1.0], [0.3, -0.2]]), np.full(3, yaw))
    np.testing.assert_allclose(out, [tangent, normal, 0.3 * tangent - 0.2 * normal], rtol=0, atol=1e-12)


def test_path_to_global_hand_computed_quarter_turn() -> None:
    # heading +90 deg: ahead is +y, left is -x
    np.testing.assert_allclose(path_to_global(np.array([[0.5, 0.25]]), np.array([np.pi / 2])),
                               [[-0.25, 0.5]], rtol=0, atol=1e-12)
    # each row uses its own heading
    out = path_to_global(np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([0.0, np.pi]))
    np.testing.assert_allclose(out, [[1.0, 0.0], [-1.0, 0.0]], rtol=0, atol=1e-12)


def test_offsets_formation_limits_at_their_edges() -> None:
    from formation_mpc.world.formation import offsets_formation

    # 100 m is allowed, beyond is not; a non-finite offset is refused even when small
    assert offsets_formation(np.array([[100.0, 0.0], [99.0, 0.0]])).size == 2
    with pytest.raises(InputError, match="within"):
        offsets_formation(np.array([[100.5, 0.0], [99.0, 0.0]]), name="f")
    with pytest.raises(InputError, match="finite"):
        offsets_formation(np.array([[np.nan, 0.0], [1.0, 0.0]]))
    with pytest.raises(InputError, match="pairs"):
        offsets_formation(np.zeros((3, 3)))
    # robots exactly 0.05 m apart are allowed; the message names the closest pair
    assert offsets_formation(np.array([[0.0, 0.0], [0.05, 0.0]])).size == 2
    with pytest.raises(InputError, match="robots 1 and 2 are 0.040 m apart"):
        offsets_formation(np.array([[0.0, 0.0], [1.0, 0.0], [1.04, 0.0]]))


def test_offsets_formation_neighbours_are_below_one_and_a_half_spacings() -> None:
    from formation_mpc.world.formation import offsets_formation

    # a row 1 m apart plus one robot 1.5 m from its neighbour: that pair is not a side
    f = offsets_formation(np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.5]]), name="row")
    assert f.side_pairs == ((0, 1),)
    assert f.name == "row"
    f = offsets_formation(np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.4]]))
    assert f.side_pairs == ((0, 1), (1, 2))
    assert f.name == "file"
    # spacing below 1 m: the threshold scales with it (1.5 x 0.4 = 0.6)
    f = offsets_formation(np.array([[0.0, 0.0], [0.0, 0.4], [0.0, 1.05]]))
    assert f.side_pairs == ((0, 1),)


def test_formation_file_name_and_messages(tmp_path) -> None:
    file = tmp_path / "pair.toml"
    file.write_text("offsets = [[0.5, 0.0], [-0.5, 0.0]]\n")
    assert make_formation(str(file)).name == str(file)
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    expected = r"expected offsets = \[\[along, lateral\], \.\.\.\] and optionally radii = \[\.\.\.\]"
    with pytest.raises(InputError, match=r"empty.toml: no 'offsets' list; " + expected):
        make_formation(str(empty))
    extra = tmp_path / "extra.toml"
    extra.write_text("offsets = [[0.5, 0.0], [-0.5, 0.0]]\nspacing = 0.5\n")
    with pytest.raises(InputError, match=r": unknown key 'spacing'; " + expected):
        make_formation(str(extra))


@pytest.mark.parametrize(("rows", "cols"), [(1, 2), (1, 3), (3, 1), (2, 1)])
def test_single_row_and_single_column_grids_are_formations(rows: int, cols: int) -> None:
    f = grid_formation(rows, cols, 0.5)
    assert f.size == rows * cols
    assert len(f.side_pairs) == rows * (cols - 1) + cols * (rows - 1)


def test_front_row_is_the_largest_along_offset_ordered_left_to_right() -> None:
    from formation_mpc.world.formation import Formation

    wide = grid_formation(2, 4, 0.5)  # lateral offsets (0.75) exceed along offsets (0.25)
    assert wide.front_row() == (0, 1, 2, 3)
    assert square_formation(0.5).front_row(tolerance=0.0) == (0, 1)
    # numbered right to left: the front row still reads left (largest lateral) to right
    f = Formation(offsets=np.array([[0.5, -0.25], [0.5, 0.25], [-0.5, 0.0]]), side_pairs=((0, 1),))
    assert f.front_row() == (1, 0)


def test_ahead_in_column_prefers_the_column_then_the_nearest_row_then_the_nearest_lateral() -> None:
    from formation_mpc.world.formation import Formation

    offsets = np.array([
        [1.0, 0.3],  # 0: ahead, same column as robot 3, two rows up
        [0.5, 0.0],  # 1: one row up, another column, 0.3 m to the side
        [0.5, 0.5],  # 2: one row up, another column, 0.2 m to the side
        [0.0, 0.3],  # 3
        [0.0, 0.0],  # 4: same row as 3
    ])
    f = Formation(offsets=offsets, side_pairs=((0, 1),))
    assert f.ahead_in_column(3) == 0
    assert f.ahead_in_column(3, tolerance=0.0) == 0
    assert f.ahead_in_column(4) == 1
    assert f.ahead_in_column(0, tolerance=0.0) is None  # a robot in the same row is not ahead
    no_column = Formation(offsets=np.delete(offsets, 0, axis=0), side_pairs=((0, 1),))
    assert no_column.ahead_in_column(2) == 1  # robot 2 here is the old robot 3: 0.2 m beats 0.3 m


def test_grid_pairs_names_and_spacing_limits() -> None:
    f = grid_formation(2, 3, 0.5)
    assert sorted(f.side_pairs) == sorted([(0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5)])
    assert f.name == "grid:2x3:0.5"
    assert square_formation(0.5).name == "square"
    assert grid_formation(1, 2, 100.0).size == 2  # 100 m is the largest spacing allowed
    for spacing in (100.5, 0.0, float("nan")):
        with pytest.raises(InputError, match="spacing"):
            grid_formation(2, 2, spacing)
    with pytest.raises(InputError, match="at least 2 robots, got 1x1"):
        grid_formation(1, 1, 0.5)
